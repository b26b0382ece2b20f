"""Worst-case evaluation on uncertainty sets (jaxrl_cc.evaluation.uncertainty), on a pure-JAX toy task; the RRLS sets'
boxes and where Walker2d-v5's nominal values sit in them (no physics compiled; the Walker2d evaluation is slow)."""

import json
import os

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxrl_cc.envs import perturb
from jaxrl_cc.evaluation import uncertainty
from jaxrl_cc.training import evaluate
from jaxrl_cc.envs.point_mass import PointMass
from jaxrl_cc.training.train import state_axes
from jaxrl_cc.evaluation.uncertainty import UncertaintySet
from tests.test_robustness import PerturbedPointMass, outward

TOY = UncertaintySet("toy", (("mass_scale", 0.5, 2.0), ("actuator_scale", 0.3, 1.0)))
TOY_1D = UncertaintySet("toy_1d", (("action_noise", 0.0, 0.4),))


def _separately(env, params, key, coords, dims, E, T):
    """Each seed's mean return at each point, every point evaluated on its own: `[S, P]`."""
    run = jax.jit(evaluate.evaluate, static_argnums=(0, 1, 4, 5))
    out = np.zeros((len(params), len(coords)))
    for p, c in enumerate(coords):
        pert = perturb.neutral().replace(**{f: jnp.float32(v) for (f, _), v in zip(dims, c)})
        for s in range(len(params)):
            out[s, p] = np.asarray(run(env, outward, params[s], key, E, T, pert).returns, np.float64).mean()
    return out


def test_the_worst_point_is_the_minimum_of_separately_evaluated_points():
    env, key, E, T = PerturbedPointMass(max_episode_steps=25), jax.random.PRNGKey(7), 3, 30
    params = jnp.array([1.5, -0.5], jnp.float32)  # two "seeds": outward and inward policies
    results = uncertainty.evaluate_sets(env, outward, params, key, [TOY, TOY_1D], E, T, per_dim=3)
    for uset in (TOY, TOY_1D):
        r = results[uset.name]
        assert r.result.returns.shape == (2, len(r.coordinates), E)
        alone = _separately(env, params, key, r.coordinates, [(n, None) for n, _, _ in uset.box], E, T)
        assert len(np.unique(alone[0])) == len(r.coordinates)  # every point differs
        np.testing.assert_allclose(r.summary["worst"], alone.min(1), rtol=1e-5)
        np.testing.assert_allclose(r.summary["mean"], alone.mean(1), rtol=1e-5)
        np.testing.assert_allclose(r.summary["quantile"], np.quantile(alone, 0.1, axis=1), rtol=1e-5)
        np.testing.assert_array_equal(r.summary["worst_index"], alone.argmin(1))
        np.testing.assert_array_equal(r.summary["worst_point"], r.coordinates[alone.argmin(1)])
    assert results["toy"].coordinates.shape == (9, 2) and results["toy_1d"].coordinates.shape == (3, 1)


def test_grid_and_sampled_points():
    np.testing.assert_allclose(uncertainty.grid_coordinates(TOY, 3),
                               [[0.5, 0.3], [0.5, 0.65], [0.5, 1.0], [1.25, 0.3], [1.25, 0.65], [1.25, 1.0],
                                [2.0, 0.3], [2.0, 0.65], [2.0, 1.0]], rtol=1e-6)
    flat = UncertaintySet("flat", (("mass_scale", 1.0, 1.0), ("obs_noise", 0.0, 0.2)))
    np.testing.assert_allclose(uncertainty.grid_coordinates(flat, 4)[:, 0], 1.0)  # a zero-width range: one value
    assert uncertainty.grid_coordinates(flat, 4).shape == (4, 2)
    a = uncertainty.sampled_coordinates(TOY, 50, jax.random.PRNGKey(0))
    assert a.shape == (50, 2) and (a >= [0.5, 0.3]).all() and (a <= [2.0, 1.0]).all()
    np.testing.assert_array_equal(a, uncertainty.sampled_coordinates(TOY, 50, jax.random.PRNGKey(0)))
    assert not np.array_equal(a, uncertainty.sampled_coordinates(TOY, 50, jax.random.PRNGKey(1)))
    perts, coords = uncertainty.set_perturbations([TOY], PointMass(), num_samples=5, key=jax.random.PRNGKey(0))
    np.testing.assert_array_equal(perts.mass_scale, coords[0][:, 0])
    np.testing.assert_array_equal(perts.obs_noise, np.zeros(5))  # the other fields nominal
    w = uncertainty.worst_case(np.array([[[1.0, 3.0], [0.0, 0.0], [5.0, 7.0]]]), quantile=0.5)  # [S=1, P=3, E=2]
    assert (w["mean"][0], w["worst"][0], w["quantile"][0], w["worst_index"][0]) == (pytest.approx(8 / 3), 0.0, 2.0, 1)
    for bad, match in ((dict(), "either per_dim"), (dict(per_dim=2, num_samples=3), "either per_dim"),
                       (dict(per_dim=0), "per_dim must be a positive int")):
        with pytest.raises(ValueError, match=match):
            uncertainty.set_perturbations([TOY], PointMass(), **bad)
    with pytest.raises(ValueError, match="quantile must be in"):
        uncertainty.worst_case(np.zeros((1, 2, 1)), quantile=10)


def test_the_rrls_walker_sets_and_where_v5_sits_in_them(walker):
    boxes_ = {n: s.box for n, s in uncertainty.SETS.items()}
    assert boxes_ == {"rrls_walker_1d": (("geom_friction[0]", 0.1, 4.0),),
                      "rrls_walker_2d": (("geom_friction[0]", 0.1, 4.0), ("body_mass[1]", 0.1, 5.0)),
                      "rrls_walker_3d": (("geom_friction[0]", 0.1, 4.0), ("body_mass[1]", 0.1, 5.0),
                                         ("body_mass[2]", 0.1, 6.0))}
    rows = uncertainty.describe(uncertainty.get("rrls_walker_3d"), walker)
    np.testing.assert_allclose([r["nominal"] for r in rows], [0.7, 3.6651914, 4.0578904], rtol=1e-6)
    assert all(0 < r["position"] < 1 for r in rows)
    perts, coords = uncertainty.grid_points(uncertainty.get("rrls_walker_2d"), walker, per_dim=2)
    np.testing.assert_allclose(perts.geom_friction[:, 0], [0.1, 0.1, 4.0, 4.0], rtol=1e-6)
    np.testing.assert_allclose(perts.body_mass[:, 1], [0.1, 5.0, 0.1, 5.0], rtol=1e-6)
    np.testing.assert_array_equal(perts.body_mass[:, 2:], np.broadcast_to(walker.model.body_mass[2:], (4, 6)))
    assert uncertainty.sets_for("point_mass", list(uncertainty.SETS)) == []
    assert [s.name for s in uncertainty.sets_for("walker2d", ["rrls_walker_1d"])] == ["rrls_walker_1d"]
    with pytest.raises(ValueError, match=r"uncertainty set 'rrls_walker_1d': geom_friction\[0\] needs a MuJoCo env"):
        uncertainty.grid_points(uncertainty.get("rrls_walker_1d"), PointMass(), 2)
    with pytest.raises(ValueError, match="unknown uncertainty set 'rrls_hopper'; allowed: rrls_walker_1d"):
        uncertainty.get("rrls_hopper")


@pytest.mark.slow
def test_walker2d_worst_point_of_an_rrls_set_is_the_minimum_of_separate_evaluations(walker):
    from jaxrl_cc.training import presets
    from jaxrl_cc.algos import td3

    config = presets.algo_config("td3", "tiny")
    params = td3.init(jax.random.PRNGKey(0), config, walker.observation_size, walker.action_size).actor_params
    policy = jax.tree_util.Partial(lambda c, p, o: td3.act(p, o, None, c, True), config)
    uset, key = uncertainty.get("rrls_walker_2d"), jax.random.PRNGKey(1)
    stacked = jax.tree.map(lambda x: x[None], params)
    r = uncertainty.evaluate_sets(walker, policy, stacked, key, [uset], 1, 5, per_dim=2)[uset.name]
    perts, _ = uncertainty.grid_points(uset, walker, 2)
    alone = evaluate.run_grid(walker, policy, stacked, key, perts, 1, 5).returns.mean(-1)
    np.testing.assert_allclose(r.summary["worst"], alone.min(1), rtol=1e-5)


# ------------------------------------------------------------------ the study: randomized runs and the trade-off
def _fake_runner(monkeypatch, calls):
    """`runner.run` replaced by test_robustness's fake run folders; a randomized run records its ranges."""
    import shutil

    from jaxrl_cc.envs import randomize as rz
    from jaxrl_cc.runs import checkpoint, runner
    from jaxrl_cc.training import presets
    from jaxrl_cc.training.train import make_train
    from tests.test_robustness import _fake_run

    def fake_run(algo=None, run_dir=None, num_seeds=None, preset=None, randomize=None, **kw):
        calls.append((algo, randomize, os.path.basename(run_dir)))
        _fake_run(run_dir, algo, num_seeds, preset)
        if randomize is not None:  # its config.json records the ranges, and its envs carry perturbations
            path = os.path.join(run_dir, "config.json")
            with open(path) as f:
                cfg = json.load(f)
            with open(path, "w") as f:
                json.dump({**cfg, "randomization": rz.resolve(randomize).to_dict()}, f)
            config, tc, env = presets.algo_config(algo, preset), presets.train_config(algo, preset), PointMass()
            trainer = make_train(presets.algo_module(algo), env, rz.resolve(randomize).sampler(env))
            init = lambda k: trainer.init(k, config, tc)  # noqa: E731
            axes = state_axes(jax.eval_shape(init, jax.random.PRNGKey(0)))
            ts = jax.jit(jax.vmap(init, out_axes=axes))(jnp.stack([jax.random.PRNGKey(s) for s in range(num_seeds)]))
            shutil.rmtree(os.path.join(run_dir, "checkpoint"))
            checkpoint.save(os.path.join(run_dir, "checkpoint"), {"ts": ts, "eval_key": jax.random.PRNGKey(10_000)},
                            meta={"config": cfg, "chunks_done": 4, "train_s": 4.0, "wall_s": 6.0})
        return {}

    monkeypatch.setattr(runner, "run", fake_run)


def test_study_trains_randomized_runs_beside_the_nominal_ones_and_reports_the_tradeoff(tmp_path, monkeypatch):
    from jaxrl_cc.study import training
    from jaxrl_cc.study.config import StudyConfig
    from jaxrl_cc.study.pipeline import run_study

    calls = []
    _fake_runner(monkeypatch, calls)
    args = StudyConfig(algos=("td3",), quick=True, run_root=str(tmp_path / "runs"), perturbations=("mass",),
                       randomize="strong")
    paths = run_study(args, argv=[])
    assert calls == [("td3", None, "td3"), ("td3", "strong", "td3+strong")]
    md = open(paths["md"]).read()
    assert "## Robustness against nominal return" in md and os.path.exists(paths["tradeoff"])
    assert "| td3 | nominal |" in md and "| td3+strong | randomized: strong, 1 per reset |" in md
    assert "No uncertainty set is defined for point_mass" in md
    js = json.load(open(paths["json"]))
    assert js["results"]["algos"]["td3+strong"]["randomization"]["ranges"]["push_impulse"] == [0.0, 20.0]
    assert js["meta"]["randomize"] == "strong"
    run_study(args, argv=[])
    assert len(calls) == 2  # both reused
    with pytest.raises(ValueError, match="trained with randomize=None, not 'strong': pass --retrain"):
        training.check_trained_as(str(tmp_path / "runs" / "td3"), None, None, "highest", None, "strong")
    for bad, match in ((dict(randomize="wild"), "--randomize 'wild' is not a preset; allowed: mild, strong"),
                       (dict(uncertainty_sets=("rrls_hopper",)), "unknown uncertainty set 'rrls_hopper'"),
                       (dict(uncertainty_points=0), r"uncertainty_points=0 is invalid; allowed: an int in 1\.\.")):
        with pytest.raises(ValueError, match=match):
            run_study(StudyConfig(**{**args.__dict__, **bad}), argv=[])


def test_tradeoff_report_of_the_uncertainty_sets(tmp_path):
    """On fake inputs: each set's worst case is the minimum over its points of each seed's mean return, averaged
    over seeds, in report.json and report.md; the figure is written."""
    from PIL import Image

    from jaxrl_cc.study import report
    from tests.test_robustness import _fake_study

    study = _fake_study(num_seeds=3)
    rng = np.random.default_rng(1)
    coords = uncertainty.grid_coordinates(uncertainty.get("rrls_walker_2d"), 3)
    for name, a in study["algos"].items():
        returns = rng.normal(300, 100, (3, len(coords), 4))
        box = [["geom_friction[0]", 0.1, 4.0], ["body_mass[1]", 0.1, 5.0]]
        nominal = [{"name": "body_mass[1]", "low": 0.1, "high": 5.0, "nominal": 3.67, "position": 0.73}]
        a["uncertainty"] = {"sets": {"rrls_walker_2d": {
            "box": box, "source": "RRLS", "coordinates": coords.tolist(), "returns": returns.tolist(),
            "terminated": np.zeros_like(returns).tolist(), "nominal": nominal}}}
    study["algos"]["td3"]["randomization"] = {"preset": "strong", "ranges": {"mass_scale": [1.0, 2.0]},
                                              "fields_per_reset": 1}
    paths = report.write_report(str(tmp_path / "report"), study)
    js = json.load(open(paths["json"]))
    for name, a in study["algos"].items():
        per_seed = np.asarray(a["uncertainty"]["sets"]["rrls_walker_2d"]["returns"]).mean(-1).min(1)
        got = js["results"]["algos"][name]["uncertainty"]["rrls_walker_2d"]
        assert got["worst"]["mean"] == pytest.approx(per_seed.mean()) and got["num_points"] == 9
        assert got["worst"]["low"] <= got["worst"]["mean"] <= got["worst"]["high"]
        assert got["quantile"]["mean"] >= got["worst"]["mean"]
    md = open(paths["md"]).read()
    worst = js["results"]["algos"]["ppo"]["uncertainty"]["rrls_walker_2d"]["worst"]
    assert "worst case over rrls_walker_2d" in md and "| td3 | randomized: strong, 1 per reset |" in md
    assert f"{worst['mean']:.3g}" in md and "body_mass[1] in [0.1, 5], nominal 3.67 (73% of the way up)" in md
    with Image.open(paths["tradeoff"]) as im:
        assert im.size[0] > 500 and np.asarray(im.convert("L")).std() > 5
