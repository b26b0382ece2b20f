"""The perturbed evaluator, the perturbation suite and the comparative study's report.

Cost: no MJX program of its own: the Walker2d suite (every named perturbation at severity 0
and at its largest, plus a push on every step, 10 steps) runs through the batched step that the
env tests share (tests/conftest.py, one program per worker); everything else runs on pure-JAX toy tasks. How each
field of `Perturbation` acts on one Walker2d step is checked in tests/test_env.py, on the batched
step program its other tests share.
"""

import csv
import json
import os

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxrl_cc import algos
from jaxrl_cc.common import stats
from jaxrl_cc.envs import robustness
from jaxrl_cc.evaluation import render
from jaxrl_cc.runs import checkpoint, runner
from jaxrl_cc.training import evaluate, presets, train, train_onpolicy
from jaxrl_cc.runs import folder as run_folder
from jaxrl_cc.algos import td3
from jaxrl_cc.envs.base import EnvState
from jaxrl_cc.envs.point_mass import INFO_KEYS, PointMass
from jaxrl_cc.envs.perturb import Perturbation, neutral
from jaxrl_cc.study import evaluation, metrics, report, training
from jaxrl_cc.study.config import StudyConfig
from jaxrl_cc.study.pipeline import run_study
from jaxrl_cc.training.train import make_train


def outward(params, obs):
    """Pushes the point away from the origin: episodes end by termination or by the time limit."""
    return jnp.clip(params * obs, -1.0, 1.0)


def python_loop_episode(env, policy, params, key, num_steps, pert=None):
    """Reference: one episode stepped in Python until terminated/truncated or num_steps."""
    state = env.reset(key) if pert is None else env.reset(key, pert)
    ret, length, term = 0.0, 0, 0.0
    for _ in range(num_steps):
        state = env.step(state, policy(params, state.obs))
        ret += float(state.reward)
        length += 1
        if state.terminated or state.truncated:
            term = float(state.terminated)
            break
    return ret, length, term


# ------------------------------------------------------------------ the done mask (PointMass)
@pytest.mark.parametrize("num_steps", [20, 60])
def test_done_mask_matches_python_loop(num_steps):
    env, key, params, E = PointMass(), jax.random.PRNGKey(3), jnp.float32(0.3), 12
    result = jax.jit(evaluate.evaluate, static_argnums=(0, 1, 4, 5))(env, outward, params, key, E, num_steps)
    keys = jax.random.split(key, E)
    ref = np.array([python_loop_episode(env, outward, params, k, num_steps) for k in keys])
    np.testing.assert_allclose(result.returns, ref[:, 0], rtol=1e-5)
    np.testing.assert_array_equal(result.lengths, ref[:, 1])
    np.testing.assert_array_equal(result.terminated, ref[:, 2])
    if num_steps == 60:  # both endings occur, and rewards after them are not counted
        assert 0 < ref[:, 2].sum() < E and (ref[:, 1] < 50).any() and (ref[:, 1] == 50).any()


@pytest.mark.parametrize("stochastic", [False, True])
def test_early_exit_while_loop_equals_the_fixed_length_scan(stochastic):
    env, key, E = PointMass(), jax.random.PRNGKey(3), 12
    pol = (lambda p, o, k: outward(p, o) + 0.1 * jax.random.normal(k, (2,))) if stochastic else outward
    run = jax.jit(evaluate.evaluate, static_argnums=(0, 1, 4, 5, 7, 8))
    for params in (jnp.float32(0.3), jnp.float32(3.0)):  # 3.0: every episode ends long before num_steps
        fixed = run(env, pol, params, key, E, 200, None, stochastic, False)
        early = run(env, pol, params, key, E, 200, None, stochastic, True)
        for a, b in zip(fixed, early):
            np.testing.assert_array_equal(a, b)
    assert int(np.max(early.lengths)) < 50  # the loop could stop early, and the results are the same
    # under vmap over programs the loop runs until every program's episodes have ended
    ps = jnp.array([0.3, 3.0], jnp.float32)
    vm = jax.vmap(lambda p: evaluate.evaluate(env, pol, p, key, E, 200, stochastic=stochastic, early_exit=True))(ps)
    for j in range(2):
        ref = run(env, pol, ps[j], key, E, 200, None, stochastic, False)
        np.testing.assert_allclose(vm.returns[j], ref.returns, rtol=1e-5)  # vmap rounds sums differently
        np.testing.assert_array_equal(vm.lengths[j], ref.lengths)


def test_stochastic_evaluation_draws_fresh_keys_and_keeps_initial_states():
    env, key = PointMass(), jax.random.PRNGKey(0)
    det = evaluate.evaluate(env, outward, jnp.float32(0.0), key, 4, 10)
    same = evaluate.evaluate(env, lambda p, o, k: outward(p, o), jnp.float32(0.0), key, 4, 10, stochastic=True)
    np.testing.assert_array_equal(det.returns, same.returns)  # a policy that ignores its key: identical
    noisy = evaluate.evaluate(env, lambda p, o, k: jax.random.uniform(k, (2,), minval=-1, maxval=1),
                              jnp.float32(0.0), key, 4, 10, stochastic=True)
    assert not np.allclose(noisy.returns, det.returns)


# ------------------------------------------------------------------ vmap over seeds x perturbations (toy)
class PerturbedPointMass(PointMass):
    """PointMass whose step honours mass, actuator, action and observation noise (cheap to compile)."""

    def step(self, state, action):
        pert = state.perturbation
        rng, k_act, k_obs = jax.random.split(state.rng, 3)
        a = jnp.clip(action + pert.action_noise * jax.random.normal(k_act, (2,)), -1.0, 1.0)
        pos = state.data + self.speed * pert.actuator_scale / pert.mass_scale * a
        reward = -jnp.linalg.norm(pos)
        terminated = (jnp.max(jnp.abs(pos)) > 2.0).astype(jnp.float32)
        step_count = state.step_count + 1
        truncated = (step_count >= self.max_episode_steps).astype(jnp.float32)
        obs = pos + pert.obs_noise * jax.random.normal(k_obs, (2,))
        info = {k: jnp.float32(0.0) for k in INFO_KEYS}
        return EnvState(pos, obs, reward, terminated, truncated, step_count, info, pert, rng)


def test_grid_equals_python_loop_over_seeds_perturbations_and_episodes():
    env, key, E, T = PerturbedPointMass(max_episode_steps=25), jax.random.PRNGKey(7), 3, 30
    params = jnp.array([1.5, -0.5], jnp.float32)  # two "seeds": outward and inward policies
    cells = [("none", 0.0), ("mass", 1.0), ("actuator", 0.25), ("action_noise", 0.4), ("obs_noise", 0.2)]
    perts = robustness.stack([robustness.make(n, s) for n, s in cells])
    grid = evaluate.run_grid(env, outward, params, key, perts, E, T)
    assert grid.returns.shape == (2, len(cells), E) and grid.lengths.dtype == np.int32
    keys = jax.random.split(key, E)
    for s in range(2):
        for p, (name, sev) in enumerate(cells):
            pert = robustness.make(name, sev)
            ref = np.array([python_loop_episode(env, outward, params[s], k, T, pert) for k in keys])
            np.testing.assert_allclose(grid.returns[s, p], ref[:, 0], rtol=1e-5, err_msg=f"seed {s}, {name}")
            np.testing.assert_array_equal(grid.lengths[s, p], ref[:, 1])
            np.testing.assert_array_equal(grid.terminated[s, p], ref[:, 2])
    assert len({float(grid.returns[0, p].sum()) for p in range(len(cells))}) == len(cells)  # every cell differs
    summary = evaluate.summarize(grid)
    np.testing.assert_allclose(summary["mean_return"], grid.returns.mean(-1), rtol=1e-6)
    assert summary["fall_rate"].shape == (2, len(cells))
    # compiled ahead of time (as the study does in threads), the same program gives the same arrays
    compiled = evaluate.lower_grid(env, outward, params, key, perts, E, T).compile()
    ahead = evaluate.run_grid(env, outward, params, key, perts, E, T, compiled=compiled)
    for a, b in zip(ahead, grid):
        np.testing.assert_array_equal(a, b)
    swapped = evaluate.run_grid(env, outward, params[::-1], key, perts, E, T, compiled=compiled)  # other leaves
    np.testing.assert_allclose(swapped.returns[::-1], grid.returns, rtol=1e-5)


# ------------------------------------------------------------------ Walker2d: the whole suite, one row per cell
@pytest.fixture(scope="module")
def walker_suite(walker, batched_step):
    """Every named perturbation at severity 0 and at its largest, `none`, and a push on every step:
    16 rows of the batched step the env tests share (tests/conftest.py), 10 steps of one untrained
    TD3 actor from one reset key (common random numbers, as `evaluate.run_grid` uses).
    Returns (cells, returns [16])."""
    config = presets.algo_config("td3", "tiny")
    params = td3.init(jax.random.PRNGKey(0), config, walker.observation_size, walker.action_size).actor_params
    act = jax.jit(lambda obs: td3.act(params, obs, None, config, True))
    sev = {n: (0.0, s.severities[-1]) for n, s in robustness.SUITE.items()}
    _, cells = robustness.grid(severities=sev, include_zero=True)
    every_step = neutral().replace(push_impulse=jnp.float32(10.0), push_rate=jnp.float32(1.0 / walker.dt))
    cells = cells + [("push every step", 10.0)]
    perts = robustness.stack([robustness.make(n, s) for n, s in cells[:-1]] + [every_step])
    keys = jnp.tile(jax.random.PRNGKey(1)[None], (len(cells), 1))
    state = jax.vmap(walker.reset)(keys, perts)
    ret, alive = np.zeros(len(cells)), np.ones(len(cells))
    for _ in range(10):
        state = batched_step(state, act(state.obs))
        ret += alive * np.asarray(state.reward)
        alive *= 1.0 - np.maximum(np.asarray(state.terminated), np.asarray(state.truncated))
    return cells, ret


def test_severity_zero_equals_nominal_exactly(walker_suite):
    cells, ret = walker_suite
    assert len(cells) == 16  # the batch size of the shared step program
    zero = [i for i, (n, s) in enumerate(cells) if s == 0.0 and n != "none"]
    assert len(zero) == len(robustness.SUITE)
    for i in zero:
        assert ret[i] == ret[0], cells[i][0]


def test_every_perturbation_changes_the_rollout(walker_suite):
    cells, ret = walker_suite
    assert np.isfinite(ret).all()
    for i, (name, s) in enumerate(cells):
        # 10 steps from a standing start barely slide the feet, and 1 push/s rarely fires in 10 steps
        # (tests/test_env.py checks both on one step from states whose feet touch the floor)
        if s != 0.0 and name not in ("friction", "push", "push every step"):
            assert abs(ret[i] - ret[0]) > 1e-4, name


def test_a_push_changes_the_trajectory(walker_suite):
    cells, ret = walker_suite
    i = cells.index(("push every step", 10.0))
    # forward reward is x velocity: +-10 N s shoves of a 23.7 kg robot change it by ~0.4 m/s per push
    assert abs(ret[i] - ret[0]) > 0.5


def test_neutral_reset_equals_no_perturbation(walker):
    reset = jax.jit(walker.reset)
    for k in jax.random.split(jax.random.PRNGKey(5), 2):
        a, b = reset(k), reset(k, neutral())
        np.testing.assert_array_equal(a.data.qpos, b.data.qpos)
        np.testing.assert_array_equal(a.data.qvel, b.data.qvel)
        # the state is bit-identical; the observation comes out of a different fused XLA program
        # (the neutral perturbation's multiplications by 1 are traced), which may round the
        # velocity part differently in the last float32 bit (seen: 4.7e-10 absolute)
        np.testing.assert_allclose(a.obs, b.obs, rtol=1e-5, atol=1e-8)
    wide = reset(jax.random.PRNGKey(5), robustness.make("init_noise", 9.0))
    spread = np.abs(np.asarray(wide.data.qvel)).max()
    assert 0.005 < spread <= 0.05  # 10x the nominal U(+-0.005)
    # the same uniform draws, 10x as wide (qvel0 = 0; qpos around qpos0)
    nominal = reset(jax.random.PRNGKey(5), neutral())
    np.testing.assert_allclose(wide.data.qvel, 10 * np.asarray(nominal.data.qvel), rtol=1e-5, atol=1e-7)
    np.testing.assert_allclose(np.asarray(wide.data.qpos) - walker.init_qpos,
                               10 * (np.asarray(nominal.data.qpos) - walker.init_qpos), rtol=1e-4, atol=1e-6)


# ------------------------------------------------------------------ the suite's severity scales
@pytest.mark.parametrize("name, bad, field", [
    ("mass", -1.0, "mass_scale"), ("friction", 1.0, "friction_scale"), ("actuator", 1.5, "actuator_scale"),
    ("obs_noise", -0.1, "obs_noise"), ("action_noise", -0.5, "action_noise"), ("push", -2.0, "push_impulse"),
    ("init_noise", -1.0, "init_noise"),
])
def test_each_perturbation_validates_its_severity(name, bad, field):
    with pytest.raises(ValueError, match=rf"perturbation '{name}' at severity {bad:g} is invalid: {field} must be"):
        robustness.make(name, bad)
    with pytest.raises(ValueError, match=f"perturbation '{name}'.*allowed severities"):
        robustness.grid([name], {name: [0.0, bad]})
    for junk in (float("nan"), "strong", True):
        with pytest.raises(ValueError, match=f"perturbation '{name}': severity must be"):
            robustness.make(name, junk)
    spec = robustness.SUITE[name]
    assert spec.severities[0] == 0.0 and list(spec.severities) == sorted(spec.severities)
    for s in spec.severities:  # the default grid is valid and strictly harder with severity
        robustness.make(name, s).validate()
    assert jax.tree.all(jax.tree.map(lambda a, b: bool(a == b), robustness.make(name, 0.0), neutral()))


def test_suite_is_shared_with_render_and_named_errors():
    assert render.PERTURBATIONS is robustness.PERTURBATIONS and list(robustness.PERTURBATIONS)[0] == "none"
    assert float(render.make_perturbation("push", 5.0).push_impulse) == 5.0
    with pytest.raises(ValueError, match="unknown perturbation 'wind'; allowed: none, mass"):
        robustness.make("wind", 1.0)
    with pytest.raises(ValueError, match="severities given for \\['push'\\]"):
        robustness.grid(["mass"], {"push": [1.0]})
    with pytest.raises(ValueError, match="push_rate must be >= 0"):
        Perturbation(push_rate=-1.0).validate()
    with pytest.raises(ValueError, match="num_steps must be a positive int"):
        evaluate.run_grid(PointMass(), outward, jnp.zeros(1), jax.random.PRNGKey(0), robustness.grid()[0], 2, 0)


def test_grid_and_curves():
    perts, cells = robustness.grid(["mass", "push"], {"push": [5.0, 0.0, 2.5]})
    assert cells == [("none", 0.0), ("mass", 0.25), ("mass", 0.5), ("mass", 0.75), ("mass", 1.0),
                     ("push", 5.0), ("push", 2.5)]
    np.testing.assert_allclose(perts.mass_scale, [1, 1.25, 1.5, 1.75, 2.0, 1, 1])
    np.testing.assert_allclose(perts.push_impulse, [0, 0, 0, 0, 0, 5.0, 2.5])
    values = np.arange(2 * len(cells)).reshape(2, len(cells))  # [S, P]
    curves = robustness.by_perturbation(values, cells, axis=1)
    sev, v = curves["push"]
    np.testing.assert_array_equal(sev, [0.0, 2.5, 5.0])
    np.testing.assert_array_equal(v, values[:, [0, 6, 5]])  # severity 0 is the nominal cell


# ------------------------------------------------------------------ the study's metrics and report
def test_metric_functions_against_hand_computed_values():
    curve = np.array([[1.0, 0.0], [3.0, 2.0], [2.0, 5.0], [4.0, 1.0]])  # [K=4, S=2]
    np.testing.assert_array_equal(metrics.max_drop(curve), [1.0, 4.0])
    at = metrics.return_at_budgets([10, 20, 30, 40], curve, [5, 20, 35, 100])
    np.testing.assert_array_equal(at[0], [np.nan, np.nan])
    np.testing.assert_array_equal(at[1:], curve[[1, 2, 3]])
    assert stats.probability_of_improvement([1, 2], [0, 2]) == pytest.approx((1 + 0 + 1 + 0.5) / 4)
    returns = np.array([[[1.0, 3.0], [0.0, 2.0], [4.0, 4.0]]])  # [S=1, P=3 (nominal first), E=2]
    m = metrics.per_seed_metrics(returns, [("none", 0.0), ("mass", 0.5), ("push", 5.0)], curve[:, :1],
                                 early_fraction=0.25, late_fraction=0.5)
    assert m["average_return"][0] == 2.0 and m["std_return"][0] == 1.0 and m["variance_return"][0] == 1.0
    assert m["return_under_perturbation"][0] == 2.5
    assert m["std_under_perturbation"][0] == pytest.approx(np.std([0, 2, 4, 4]))
    assert m["early_performance"][0] == 1.0 and m["late_variance"][0] == pytest.approx(1.0)  # var(2, 4)
    v, lo, hi = stats.bootstrap_ci([1.0, 2.0, 3.0, 10.0], stats.iqm)
    assert v == 2.5 and lo <= v <= hi
    # the vectorized IQM path gives the interval of a per-resample loop over stats.iqm
    assert stats.bootstrap_ci([1.0, 2.0, 3.0, 10.0, 4.0], stats.iqm, num_boot=300) == \
        stats.bootstrap_ci([1.0, 2.0, 3.0, 10.0, 4.0], lambda r: stats.iqm(r), num_boot=300)
    with pytest.raises(ValueError, match="confidence must be in"):  # checked for every statistic, not just the mean
        stats.bootstrap_ci([1.0, 2.0, 3.0], stats.iqm, confidence=95)


def _fake_study(num_seeds=3):
    rng = np.random.default_rng(0)
    _, cells = robustness.grid(["mass", "push"])
    algos = {}
    for j, name in enumerate(("td3", "ppo")):
        steps = [1000 * (k + 1) * (j + 1) for k in range(6)]
        algos[name] = {"algo": name, "run_dir": f"/fake/{name}", "labels": [f"seed={s}" for s in range(num_seeds)],
                       "env": "walker2d", "preset": "default", "device": "cpu", "algo_config": {}, "train_config": {},
                       "curves": {"env_steps": steps, "train_s": [2.0 * (k + 1) for k in range(6)],
                                  "wall_s": [2.5 * (k + 1) for k in range(6)],
                                  "eval_return": (100 * np.arange(1, 7)[:, None] + rng.normal(0, 10, (6, num_seeds))).tolist()},
                       "train_s": 12.0, "compile_s": 3.0, "env_steps_per_seed": steps[-1], "env_steps_per_s_total": 1e4,
                       "returns": rng.normal(500 - 100 * j, 50, (num_seeds, len(cells), 4)).tolist(),
                       "lengths": np.full((num_seeds, len(cells), 4), 1000).tolist(),
                       "terminated": np.zeros((num_seeds, len(cells), 4)).tolist(),
                       "cells": [list(c) for c in cells], "eval_s": 1.5}
    meta = {"command": "fake", "device": "cpu", "env": "walker2d", "eval_episodes": 4, "eval_steps": 1000,
            "num_cells": len(cells), "early_fraction": 0.1, "late_fraction": 0.25, "notes": []}
    return {"meta": meta, "algos": algos}


def test_report_writer_on_fake_inputs(tmp_path):
    from PIL import Image

    study = _fake_study()
    paths = report.write_report(str(tmp_path / "report"), study)
    assert sorted(os.listdir(tmp_path / "report")) == ["learning_curves.png", "report.json", "report.md", "robustness.png"]
    for png in ("learning_curves", "robustness"):
        with Image.open(paths[png]) as im:
            assert im.size[0] > 500 and np.asarray(im.convert("L")).std() > 5
    with open(paths["json"]) as f:
        js = json.load(f)
    res = js["results"]["algos"]["td3"]
    nominal = np.asarray(study["algos"]["td3"]["returns"])[:, 0].mean(-1)
    assert res["average_return"]["mean"] == pytest.approx(nominal.mean())
    assert res["average_return"]["low"] <= res["average_return"]["mean"] <= res["average_return"]["high"]
    assert js["results"]["step_budgets"] == [600, 1500, 3000, 6000]  # 10/25/50/100% of the shortest run
    assert res["return_at_budget"][0]["mean"] is None  # no evaluation before 1000 steps: NaN -> null
    assert set(js["results"]["probability_of_improvement"]) == {"td3>ppo", "ppo>td3"}
    assert res["robustness"]["push"]["severities"] == list(robustness.SUITE["push"].severities)
    assert js["paper"]["td3"]["average_return"] == 3813.95 and "average_return" in js["definitions"]
    md = open(paths["md"]).read()
    for text in ("Average Return under Perturbation", "3,814", "Probability of improvement", "## Definitions",
                 "Sample efficiency", "**push**", "| td3>ppo |"):
        assert text in md, text


def _fake_run(run_dir, algo, num_seeds, preset="cheap"):
    """A run folder in runner.run's format (untrained state: nothing is learned, no training compiled)."""
    env = PointMass()
    config, tc = presets.algo_config(algo, preset), presets.train_config(algo, preset)
    tr = (train_onpolicy.make_train if algos.get(algo).on_policy else make_train)(presets.algo_module(algo), env)
    axes = train.state_axes(jax.eval_shape(lambda k: tr.init(k, config, tc), jax.random.PRNGKey(0)))
    keys = jnp.stack([jax.random.PRNGKey(s) for s in range(num_seeds)])
    ts = jax.jit(jax.vmap(lambda k: tr.init(k, config, tc), out_axes=axes))(keys)
    labels = [f"seed={s}" for s in range(num_seeds)]
    os.makedirs(run_dir, exist_ok=True)
    resolved = {"args": {"algo": algo, "preset": preset, "num_seeds": num_seeds}, "algo": algo, "preset": preset, "env": "point_mass", "labels": labels, "sweep_field": None,
                "sweep_values": [None], "algo_config": run_folder.config_dict(config),
                "train_config": run_folder.config_dict(tc), "device": "cpu", "packages": checkpoint.package_versions()}
    with open(os.path.join(run_dir, "config.json"), "w") as f:
        json.dump(resolved, f, default=str)
    checkpoint.save(os.path.join(run_dir, "checkpoint"), {"ts": ts, "eval_key": jax.random.PRNGKey(10_000)},
                    meta={"config": resolved, "chunks_done": 4, "train_s": 4.0, "wall_s": 6.0})
    with open(os.path.join(run_dir, "metrics.csv"), "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=["program", "seed", "env_steps", "wall_s", "train_s", "eval_return"])
        w.writeheader()
        for k in range(4):
            for s, lab in enumerate(labels):
                w.writerow({"program": lab, "seed": s, "env_steps": 500 * (k + 1), "wall_s": k + 1.5,
                            "train_s": k + 1.0, "eval_return": -20 + 4 * k + s})
    with open(os.path.join(run_dir, "summary.json"), "w") as f:
        json.dump({"train_s": 4.0, "compile_and_warmup_s": 1.0, "env_steps_per_program": 2000, "final_eval_return": [-8, -7],
                   "env_steps_per_s_total": 1000.0, "run_dir": run_dir}, f)
    return {"run_dir": run_dir}


def test_study_end_to_end_resumes_from_finished_and_interrupted_runs(tmp_path, monkeypatch, capsys):
    """`--quick` with the training replaced by fake run folders: evaluation, report, resume and cache."""
    calls = []

    def fake_run(algo=None, run_dir=None, num_seeds=None, preset=None, resume=None, time_budget_s=None, **kw):
        if resume is not None:  # an interrupted run: only summary.json was missing
            calls.append(("resume", os.path.basename(resume), time_budget_s))
            with open(os.path.join(resume, "summary.json.bak")) as f, open(os.path.join(resume, "summary.json"), "w") as g:
                g.write(f.read())
            return {}
        calls.append(algo)
        return _fake_run(run_dir, algo, num_seeds, preset)

    monkeypatch.setattr(runner, "run", fake_run)
    root = tmp_path / "runs"
    args = StudyConfig(algos=("td3", "ppo"), quick=True, run_root=str(root), perturbations=("mass", "push"))
    paths = run_study(args, argv=["--quick"])
    assert calls == ["td3", "ppo"]
    printed = capsys.readouterr().out
    assert "[td3] evaluating 2 seeds x 9 cells x 4 episodes x 50 steps" in printed and "[ppo] evaluating" in printed
    js = json.load(open(paths["json"]))
    assert js["meta"]["num_seeds"] == 2 and js["meta"]["eval_steps"] == 50 and js["meta"]["preset"] == "cheap"
    returns = np.asarray(js["raw"]["td3"]["returns"])
    assert returns.shape == (2, 1 + 4 + 4, 4)  # seeds x (nominal + mass + push severities) x episodes
    assert np.isfinite(returns).all() and (returns < 0).all()  # PointMass rewards are minus distances
    assert all(os.path.exists(root / a / "robustness.npz") for a in ("td3", "ppo"))
    assert js["results"]["algos"]["td3"]["eval_device"] == "cpu:cpu"  # the cache records where it was computed
    assert "| evaluated on (robustness grid) | cpu:cpu | cpu:cpu |" in open(paths["md"]).read()
    # the same command again: nothing trained, the evaluation cached, the same numbers
    os.replace(root / "td3" / "summary.json", root / "td3" / "summary.json.bak")  # td3 was cut off
    run_study(StudyConfig(**{**args.__dict__, "budget_s": 10.0}), argv=["--quick"])
    assert calls == ["td3", "ppo", ("resume", "td3", 4.0)]  # 10 s budget - 6 s already spent
    np.testing.assert_array_equal(np.asarray(json.load(open(paths["json"]))["raw"]["td3"]["returns"]), returns)
    # as on an accelerator: both grids compiled ahead of time in threads give the cached numbers
    dirs, cells = [str(root / a) for a in ("td3", "ppo")], ("mass", "push")
    assert evaluation.precompile_evaluations(dirs, cells, 4, 50, 0, reevaluate=True) == {}  # CPU: compiled as used
    with monkeypatch.context() as m:
        m.setattr(jax, "default_backend", lambda: "gpu")
        assert evaluation.precompile_evaluations(dirs, cells, 4, 50, 0) == {}  # everything is cached already
        compiled = evaluation.precompile_evaluations(dirs, cells, 4, 50, 0, reevaluate=True)
    assert sorted(compiled) == sorted(dirs) and "evaluation grids of 2 runs at once" in capsys.readouterr().out
    again = evaluation.evaluate_run(dirs[0], cells, 4, 50, 0, reevaluate=True, inputs=compiled[dirs[0]])
    np.testing.assert_array_equal(again["returns"], returns)
    # finished runs given explicitly
    out = run_study(StudyConfig(runs=[str(root / "ppo")], out=str(tmp_path / "r2"), eval_episodes=4,
                                eval_steps=50, perturbations=("mass", "push")), argv=[])
    js = json.load(open(out["json"]))
    assert list(js["results"]["algos"]) == ["ppo"] and np.asarray(js["raw"]["ppo"]["returns"]).shape == (2, 9, 4)
    # a DDPG run is named as such, though it runs td3's module
    _fake_run(str(tmp_path / "d"), "ddpg", 2)
    capsys.readouterr()
    run_study(StudyConfig(runs=[str(tmp_path / "d")], out=str(tmp_path / "r3"), eval_episodes=2, eval_steps=20,
                          perturbations=("mass",)), argv=[])
    assert "[ddpg] evaluating 2 seeds" in capsys.readouterr().out
    with pytest.raises(FileNotFoundError, match="is not a finished run"):
        run_study(StudyConfig(runs=[str(tmp_path)]), argv=[])


def _record_runs(monkeypatch, option: str) -> list[tuple]:
    """Replace `runner.run` by `_fake_run`, recording `(algo, value of option)` for every call."""
    calls = []

    def fake_run(algo=None, run_dir=None, num_seeds=None, preset=None, **kw):
        calls.append((algo, kw.get(option)))
        return _fake_run(run_dir, algo, num_seeds, preset)

    monkeypatch.setattr(runner, "run", fake_run)
    return calls


def test_study_train_only_then_evaluate_with_per_algorithm_targets(tmp_path, monkeypatch):
    """--train-only trains (with each algorithm's --stop-at-return passed to the runner) and writes no
    report; the same study without it then reuses the finished runs and only evaluates them."""
    calls = _record_runs(monkeypatch, "stop_at_return")
    root = tmp_path / "runs"
    args = StudyConfig(algos=("td3", "ppo"), quick=True, run_root=str(root), perturbations=("mass",),
                       stop_at_return=["td3=-5.5"], train_only=True)
    assert run_study(args, argv=[]) == {}
    assert calls == [("td3", -5.5), ("ppo", None)]
    assert run_folder.finished(str(root / "td3")) and not os.path.exists(root / "report")
    paths = run_study(StudyConfig(**{**args.__dict__, "train_only": False}), argv=[])
    assert len(calls) == 2 and os.path.exists(paths["json"])  # nothing trained again
    for bad, match in ((dict(stop_at_return=["sac=4500"]), "--stop-at-return: sac not among --algos"),
                       (dict(stop_at_return=["td3=nan"]), "must be finite"),
                       (dict(stop_at_return=["td3=high"]), "N must be a number"),
                       (dict(runs=[str(root / "td3")]), "--train-only trains RUN_ROOT/ALGO")):
        with pytest.raises(ValueError, match=match):
            run_study(StudyConfig(**{**args.__dict__, **bad}), argv=[])


def test_study_eval_in_loop_reaches_the_runner(tmp_path, monkeypatch):
    calls = _record_runs(monkeypatch, "eval_in_loop")
    args = StudyConfig(algos=("td3", "ppo"), quick=True, run_root=str(tmp_path / "runs"), perturbations=("mass",),
                       eval_in_loop=True, train_only=True)
    assert run_study(args, argv=[]) == {}
    assert calls == [("td3", True), ("ppo", True)]


def test_study_buffer_size_per_algorithm_reaches_the_runner_and_is_never_silently_dropped(tmp_path, monkeypatch):
    calls = _record_runs(monkeypatch, "buffer_size")
    root = tmp_path / "runs"
    kept = presets.train_config("td3", "cheap").buffer_size  # what _fake_run records as trained
    args = StudyConfig(algos=("td3", "ppo"), quick=True, run_root=str(root), perturbations=("mass",),
                       buffer_size=[f"td3={kept}"], train_only=True)
    assert run_study(args, argv=[]) == {}
    assert calls == [("td3", kept), ("ppo", None)]
    assert run_study(args, argv=[]) == {} and len(calls) == 2  # same capacity: reused
    with pytest.raises(ValueError, match=rf"trained with buffer_size={kept}, not 123: pass --retrain"):
        run_study(StudyConfig(**{**args.__dict__, "buffer_size": ["td3=123"]}), argv=[])
    with pytest.raises(ValueError, match="--buffer-size: ppo has no replay buffer"):
        run_study(StudyConfig(**{**args.__dict__, "buffer_size": ["ppo=1000"]}), argv=[])
    with pytest.raises(ValueError, match="--buffer-size: sac not among --algos"):
        run_study(StudyConfig(**{**args.__dict__, "buffer_size": ["sac=1000"]}), argv=[])


def test_study_entries_with_a_preset_train_under_it(tmp_path, monkeypatch):
    """`--algos td3 td3@fast`: TD3 under the study's preset and under `fast`, each in its own folder;
    a bad preset in an entry is refused by name."""
    calls = []

    def fake_run(algo=None, run_dir=None, num_seeds=None, preset=None, **kw):
        calls.append((algo, preset, os.path.basename(run_dir)))
        return _fake_run(run_dir, algo, num_seeds, preset)

    monkeypatch.setattr(runner, "run", fake_run)
    args = StudyConfig(algos=("td3", "td3@fast"), preset="cheap", num_seeds=2, run_root=str(tmp_path),
                       perturbations=("mass",), train_only=True)
    assert run_study(args, argv=[]) == {}
    assert calls == [("td3", "cheap", "td3"), ("td3", "fast", "td3@fast")]
    with pytest.raises(ValueError, match="--algos td3@nope: unknown preset 'nope'; allowed: default, tiny, cheap, fast"):
        run_study(StudyConfig(**{**args.__dict__, "algos": ("td3@nope",)}), argv=[])
