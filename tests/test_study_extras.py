"""The study's hyperparameter sweep and its Gymnasium cross-simulator check.

Cost (~45 s on one CPU core): one compiled MJX Walker2d step (unbatched, ~20 s), Gymnasium
episodes of at most 30 steps, PointMass evaluations of fake run folders; the sweep's training
is faked (and stopped before compiling where the runner's tied sweep is checked). A real
tied-learning-rate TD3 sweep through `run_study` with `--quick` is marked slow (`-m slow`).
"""

import json
import os

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxrl_cc.evaluation import gym_eval
from jaxrl_cc.runs import checkpoint, plan, policy_io, runner
from jaxrl_cc.training import presets
from jaxrl_cc.runs import folder as run_folder
from jaxrl_cc.algos import td3
from jaxrl_cc.deploy import play
from jaxrl_cc.deploy import policy as deployed
from jaxrl_cc.envs.perturb import neutral
from jaxrl_cc.study import evaluation, report, sweeps, training
from jaxrl_cc.study.config import StudyConfig
from jaxrl_cc.study.pipeline import run_study
from tests.test_robustness import _fake_run, _fake_study


E, T = 8, 20  # episodes and steps of the MJX-vs-Gymnasium rollouts


def _untrained_td3(walker, key=0):
    config = presets.algo_config("td3", "tiny")
    init = jax.jit(lambda k: td3.init(k, config, walker.observation_size, walker.action_size).actor_params)
    params = init(jax.random.PRNGKey(key))
    return config, jax.tree_util.Partial(policy_io.deterministic_act, config), params


# ------------------------------------------------------------------ Gymnasium vs MJX
def test_gymnasium_rollout_matches_mjx_from_the_same_states(walker, single_step):
    """Same initial states, same deterministic policy, 20 steps: MJX (float32, solver 8/8) vs CPU MuJoCo.

    The untrained actor drives the walker to fall in ~15 steps, through contacts: a closed-loop
    test of the whole path (obs -> float32 policy -> action -> physics -> reward -> health).
    One-step reward errors are <= 2e-4 (tests/test_env.py); we observe <= 3e-5 on the 20-step
    returns and allow 0.01 absolute plus 1e-3 relative. The MJX side steps one environment at
    a time, through the unbatched step program the env tests share (tests/conftest.py).
    """
    _, policy, params = _untrained_td3(walker)
    step, act = single_step, jax.jit(policy)
    ret, length, term = np.zeros(E), np.zeros(E, np.int32), np.zeros(E)
    qpos, qvel = [], []
    for e, key in enumerate(jax.random.split(jax.random.PRNGKey(1), E)):
        # with the neutral Perturbation, as every state the shared step program takes
        state = walker.reset(key, neutral())
        qpos.append(np.asarray(state.data.qpos)), qvel.append(np.asarray(state.data.qvel))
        for _ in range(T):
            state = step(state, act(params, state.obs))
            ret[e] += float(state.reward)
            length[e] += 1
            if state.terminated or state.truncated:
                term[e] = float(state.terminated)
                break
    assert step.jitted._cache_size() == 1  # the states from reset and from a step: one program
    gym = gym_eval.evaluate_on_gymnasium(policy, params, E, seed=0, max_steps=T,
                                         initial_states=(np.stack(qpos), np.stack(qvel)))
    assert gym.returns.shape == gym.lengths.shape == gym.terminated.shape == (E,) and gym.lengths.dtype == np.int32
    np.testing.assert_array_equal(gym.lengths, length)
    np.testing.assert_array_equal(gym.terminated, term)
    np.testing.assert_allclose(gym.returns, ret, rtol=1e-3, atol=1e-2)
    assert term.any() and np.ptp(ret) > 0.1  # falls happen, and the episodes differ


def test_gymnasium_evaluator_on_its_own_resets(walker):
    _, policy, params = _untrained_td3(walker, key=3)
    r = gym_eval.evaluate_on_gymnasium(policy, params, episodes=3, seed=5, max_steps=30)
    assert r.returns.shape == (3,) and np.isfinite(r.returns).all()
    assert r.lengths.dtype == np.int32 and ((1 <= r.lengths) & (r.lengths <= 30)).all()
    assert len(set(r.returns.tolist())) == 3  # seeds 5, 6, 7: three different initial states
    # the form policy_io.load_policy returns: parameters bound inside, params=None
    bound = jax.tree_util.Partial(policy, params)
    again = gym_eval.evaluate_on_gymnasium(bound, None, episodes=3, seed=5, max_steps=30)
    np.testing.assert_array_equal(again.returns, r.returns)
    with pytest.raises(ValueError, match="initial_states need 2 rows"):
        gym_eval.evaluate_on_gymnasium(policy, params, 2, initial_states=(np.zeros((3, 9)), np.zeros((3, 9))))
    with pytest.raises(ValueError, match=r"episodes=0 is invalid; allowed: an int in 1\.\."):
        gym_eval.evaluate_on_gymnasium(policy, params, 0)


def _fake_walker_run(run_dir, walker, num_seeds=2, **changes):
    """A TD3 Walker2d run folder with random actor weights (nothing compiled: the state is built from shapes);
    `changes` of the tiny preset's config."""
    config, tc = presets.algo_config("td3", "tiny").replace(**changes), presets.train_config("td3", "tiny")
    template = policy_io.state_template(td3, config, tc, walker, num_seeds)
    rng = np.random.default_rng(0)
    ts = jax.tree.map(lambda s: (0.3 * rng.standard_normal(s.shape)).astype(s.dtype)
                      if jnp.issubdtype(s.dtype, jnp.floating) else np.zeros(s.shape, s.dtype), template)
    if config.normalize_obs:  # statistics of something: a positive variance
        stats = ts.agent.actor_params["obs_norm"]
        ts = ts.replace(agent=ts.agent.replace(actor_params={**ts.agent.actor_params, "obs_norm": stats._replace(
            var=np.abs(stats.var) + 0.5)}))
    labels = [f"seed={s}" for s in range(num_seeds)]
    resolved = {"args": {"algo": "td3", "sweep": None}, "algo": "td3", "preset": "tiny", "env": "walker2d",
                "env_options": {"physics_precision": walker.physics_precision}, "labels": labels, "sweep_field": None, "sweep_values": [None],
                "algo_config": run_folder.config_dict(config), "train_config": run_folder.config_dict(tc)}
    os.makedirs(run_dir)
    with open(os.path.join(run_dir, "config.json"), "w") as f:
        json.dump(resolved, f, default=str)
    checkpoint.save(os.path.join(run_dir, "checkpoint"), {"ts": ts, "eval_key": jax.random.PRNGKey(10_000)},
                    meta={"config": resolved, "chunks_done": 1, "train_s": 1.0, "wall_s": 1.0})
    with open(os.path.join(run_dir, "summary.json"), "w") as f:
        json.dump({"env_steps_per_program": 1024, "train_s": 1.0, "final_eval_return": [0.0] * num_seeds}, f)
    return ts


def test_study_gym_check_on_a_walker_run_reuses_the_mjx_initial_states(tmp_path, walker, monkeypatch):
    """The check plays each program's exported policy through the deploy runner's loop (`jaxrl_cc.deploy.play`)."""
    run_dir = str(tmp_path / "td3")
    ts = _fake_walker_run(run_dir, walker)
    seen = []
    real = play.play

    def spy(policy, env_id, episodes, seed, max_steps, initial_states=None, perturb=None):
        assert env_id == "Walker2d-v5" and isinstance(policy, deployed.DeployedPolicy)
        seen.append((policy, initial_states))
        return real(policy, env_id, episodes, seed, max_steps, initial_states, perturb)

    monkeypatch.setattr(play, "play", spy)
    out = evaluation.gym_evaluate_run(run_dir, num_episodes=2, num_steps=25, seed=0, eval_episodes=4)
    assert out["returns"].shape == out["lengths"].shape == (2, 2) and np.isfinite(out["returns"]).all()
    assert not out["cached"] and len(seen) == 2 and out["artifact"] in ("onnx", "numpy")
    # program 1's policy, and the initial states of the MJX evaluation's first 2 of 4 episodes
    obs = np.random.default_rng(0).normal(size=(64, walker.observation_size)).astype(np.float32)
    jax_policy, _ = policy_io.policy_from_state(td3, presets.algo_config("td3", "tiny"), ts, program=1)
    np.testing.assert_allclose(seen[1][0](obs), np.asarray(jax_policy(obs)), atol=1e-5)
    assert np.abs(seen[1][0](obs) - seen[0][0](obs)).max() > 1e-3  # the two programs differ
    keys = jax.random.split(jax.random.PRNGKey(20_000), 4)[:2]
    np.testing.assert_allclose(seen[0][1][0], np.asarray(jax.vmap(walker.reset)(keys).data.qpos), atol=1e-7)
    again = evaluation.gym_evaluate_run(run_dir, num_episodes=2, num_steps=25, seed=0, eval_episodes=4)
    assert again["cached"] and len(seen) == 2
    np.testing.assert_array_equal(again["returns"], out["returns"])


def test_report_shows_mjx_and_gymnasium_side_by_side(tmp_path):
    study = _fake_study(num_seeds=3)
    rng = np.random.default_rng(1)
    for a in study["algos"].values():
        mjx = np.asarray(a["returns"])[:, 0, :2]
        a["gym"] = {"returns": (mjx - 10.0 + rng.normal(0, 1, mjx.shape)).tolist(),
                    "lengths": np.full(mjx.shape, 1000).tolist(), "terminated": np.zeros(mjx.shape).tolist(),
                    "gym_s": 1.0}
    paths = report.write_report(str(tmp_path), study)
    g = json.load(open(paths["json"]))["results"]["algos"]["td3"]["gymnasium"]
    mjx = np.asarray(study["algos"]["td3"]["returns"])[:, 0, :2].mean(1)
    assert g["episodes"] == 2 and g["mjx_return"]["mean"] == pytest.approx(mjx.mean())
    assert g["difference"]["mean"] == pytest.approx(np.mean(np.asarray(study["algos"]["td3"]["gym"]["returns"]).mean(1) - mjx))
    assert -12 < g["difference"]["mean"] < -8 and g["gym_length"] == 1000
    md = open(paths["md"]).read()
    assert "| algorithm | MJX return | Gymnasium return | Gymnasium - MJX (paired) |" in md and "| ppo | " in md
    assert "sweep.png" not in os.listdir(tmp_path) and "Hyperparameter sensitivity" not in md


# ------------------------------------------------------------------ the sweep
def test_sweep_resolution():
    fields, values = sweeps.resolve_sweep("lr", "sac", "default")
    assert fields == ("actor_lr", "critic_lr", "alpha_lr") and values == [3e-5, 9.5e-5, 3e-4, 9.5e-4, 3e-3]
    assert sweeps.resolve_sweep("lr", "td3", "cheap", quick=True) == (("actor_lr", "critic_lr"), [3.2e-4, 1e-3, 3.2e-3])
    assert sweeps.resolve_sweep("lr", "ppo", "cheap", quick=True) == (("lr",), [9.5e-4, 3e-3, 9.5e-3])
    assert sweeps.resolve_sweep("lr=1e-4,1e-3", "ppo", "default") == (("lr",), [1e-4, 1e-3])
    assert sweeps.resolve_sweep("actor_lr=1e-4,1e-3", "ppo", "default") is None  # PPO has one lr: skipped
    assert sweeps.resolve_sweep("tau+gamma=0.5,0.9", "td3", "default") == (("tau", "gamma"), [0.5, 0.9])
    for spec, pattern in (("gamma", "give the values"), ("lr=1e-3", "at least two distinct"),
                          ("lr=-1e-3,1e-3", "must be > 0"), ("=1,2", "expected lr")):
        with pytest.raises(ValueError, match=pattern):
            sweeps.resolve_sweep(spec, "td3", "default")
    with pytest.raises(ValueError, match="none of ppo has that field"):
        run_study(StudyConfig(algos=("ppo",), quick=True, sweep="actor_lr=1e-3,3e-3"), argv=[])
    with pytest.raises(ValueError, match="cannot be combined with --runs"):
        run_study(StudyConfig(runs=["x"], sweep="lr"), argv=[])


def _fake_sweep_run(run_dir, algo, num_seeds, seed, sweep, preset="cheap"):
    """A finished sweep run folder in runner.run's format: labels value-major, one final return per program."""
    fields, values = sweep.split("=")
    values = [float(v) for v in values.split(",")]
    labels = [f"seed={seed + s},{fields}={v:g}" for v in values for s in range(num_seeds)]
    final = [-10.0 + 3.0 * i + 0.5 * s for i in range(len(values)) for s in range(num_seeds)]
    config = presets.algo_config(algo, preset)
    os.makedirs(os.path.join(run_dir, "checkpoint"))
    with open(os.path.join(run_dir, "config.json"), "w") as f:
        json.dump({"args": {"algo": algo, "sweep": sweep}, "algo": algo, "preset": preset, "env": "point_mass",
                   "labels": labels, "sweep_field": fields, "sweep_values": values,
                   "algo_config": run_folder.config_dict(config), "train_config": {}}, f, default=str)
    with open(os.path.join(run_dir, "metrics.csv"), "w") as f:
        f.write("program,env_steps,eval_return\n")
    with open(os.path.join(run_dir, "summary.json"), "w") as f:
        json.dump({"programs": labels, "final_eval_return": final, "env_steps_per_program": 1000, "train_s": 2.0,
                   "compile_and_warmup_s": 1.0}, f)
    return {"programs": labels}


def test_quick_study_sweep_writes_plot_table_and_json(tmp_path, monkeypatch):
    """--quick --sweep lr with the training faked (main runs as in test_robustness; sweep runs as above)."""
    from PIL import Image

    calls = []

    def run(**kw):
        calls.append((kw["algo"], kw.get("sweep"), kw["num_seeds"]))
        if kw.get("sweep"):
            return _fake_sweep_run(kw["run_dir"], kw["algo"], kw["num_seeds"], kw["seed"], kw["sweep"], kw["preset"])
        return _fake_run(kw["run_dir"], kw["algo"], kw["num_seeds"], kw["preset"])

    monkeypatch.setattr(runner, "run", run)
    root = tmp_path / "runs"
    args = StudyConfig(algos=("td3", "ppo"), quick=True, run_root=str(root), perturbations=("mass",), sweep="lr")
    paths = run_study(args, argv=["--quick", "--sweep", "lr"])
    assert calls == [("td3", None, 2), ("ppo", None, 2), ("td3", "actor_lr+critic_lr=0.00032,0.001,0.0032", 2),
                     ("ppo", "lr=0.00095,0.003,0.0095", 2)]
    js = json.load(open(paths["json"]))
    sw = js["results"]["sweep"]["algos"]
    assert sw["td3"]["fields"] == ["actor_lr", "critic_lr"] and sw["ppo"]["fields"] == ["lr"]
    assert sw["td3"]["values"] == [3.2e-4, 1e-3, 3.2e-3] and sw["td3"]["default"] == 1e-3
    np.testing.assert_allclose(sw["ppo"]["per_seed"], [[-10, -9.5], [-7, -6.5], [-4, -3.5]])  # [values, seeds]
    np.testing.assert_allclose(sw["ppo"]["mean"], [-9.75, -6.75, -3.75])
    assert sw["ppo"]["ci"][0] == [-10.0, -9.5] and sw["ppo"]["best_value"] == 9.5e-3 and sw["ppo"]["spread"] == 6.0
    assert js["raw_sweep"]["algos"]["td3"]["run_dir"] == str(root / "sweep-lr" / "td3")
    md = open(paths["md"]).read()
    for text in ("## Hyperparameter sensitivity: final return against `lr`", "td3: actor_lr, critic_lr; ppo: lr",
                 "| td3 | 0.001 (default) | 1 | -6.75 [-7, -6.5] | 2 |", "| ppo | 0.0095 | 3.17 |",
                 "| ppo | 0.0095 | -3.75 | 0.00095 | -9.75 | 6 |", "no Gymnasium equivalent"):
        assert text in md, text
    with Image.open(paths["sweep"]) as im:
        assert im.size[0] > 500 and np.asarray(im.convert("L")).std() > 5
    # run again: the sweep run is reused; another grid in the same folder is refused
    again = dict(algo="ppo", run_dir=str(root / "sweep-lr" / "ppo"), preset="cheap", num_seeds=2, seed=0,
                 budget_s=None, total_env_steps=None, eval_every=None, checkpoint_every=5, retrain=False)
    assert training.train(**again, sweep="lr=0.00095,0.003,0.0095") == "reused" and len(calls) == 4
    with pytest.raises(ValueError, match="was trained with sweep='lr=0.00095,0.003,0.0095', not 'lr=0.001,0.01'"):
        training.train(**again, sweep="lr=0.001,0.01")


def test_runner_sets_tied_sweep_fields_together(tmp_path, monkeypatch):
    """`runner.run(sweep="actor_lr+critic_lr=...")` gives each program both learning rates (stopped before compiling)."""
    replaced = []
    real_replace = td3.Config.replace

    def replace(self, **changes):
        replaced.append(changes)
        return real_replace(self, **changes)

    class Built(Exception):
        pass

    def stop(*_, **__):  # called right after the programs' configs are stacked
        raise Built

    monkeypatch.setattr(td3.Config, "replace", replace)
    monkeypatch.setattr(plan.rb, "check_capacity", stop)
    with pytest.raises(Built):
        runner.run(algo="td3", preset="cheap", num_seeds=2, sweep="actor_lr+critic_lr=1e-3,3e-4",
                   run_dir=str(tmp_path / "r"), quiet=True)
    tied = [c for c in replaced if c]
    # each value once to check it, once to stack it (its seeds repeat it): both fields set together
    assert tied == [{"actor_lr": 1e-3, "critic_lr": 1e-3}, {"actor_lr": 3e-4, "critic_lr": 3e-4}] * 2
    with pytest.raises(ValueError, match="--sweep nonsense: not a numeric hyperparameter"):
        runner.run(algo="td3", preset="cheap", sweep="actor_lr+nonsense=1,2", run_dir=str(tmp_path / "r"), quiet=True)


@pytest.mark.slow
def test_quick_study_real_sweep_trains_one_program(tmp_path, monkeypatch):
    """--quick --sweep lr=...: the main runs faked, the sweep trained for real (~15 s of compilation)."""
    from PIL import Image

    real_run, calls, replaced = runner.run, [], []

    def run(**kw):
        calls.append(kw.get("sweep"))
        if kw.get("sweep"):
            return real_run(**kw)
        return _fake_run(kw["run_dir"], kw["algo"], kw["num_seeds"], kw["preset"])

    real_replace = td3.Config.replace

    def replace(self, **changes):
        replaced.append(changes)
        return real_replace(self, **changes)

    monkeypatch.setattr(runner, "run", run)
    monkeypatch.setattr(td3.Config, "replace", replace)
    root = tmp_path / "runs"
    args = StudyConfig(algos=("td3",), quick=True, num_seeds=1, run_root=str(root), perturbations=("mass",),
                       sweep="lr=1e-3,3e-4", total_env_steps=["td3=1300"])
    paths = run_study(args, argv=["--quick", "--sweep", "lr=1e-3,3e-4"])
    assert calls == [None, "actor_lr+critic_lr=0.001,0.0003"]
    # both learning rates of each program were set to the value (runner's tied sweep)
    assert {"actor_lr": 1e-3, "critic_lr": 1e-3} in replaced and {"actor_lr": 3e-4, "critic_lr": 3e-4} in replaced
    summary = json.load(open(root / "sweep-lr" / "td3" / "summary.json"))
    assert summary["programs"] == ["seed=0,actor_lr+critic_lr=0.001", "seed=0,actor_lr+critic_lr=0.0003"]
    js = json.load(open(paths["json"]))
    sw = js["results"]["sweep"]["algos"]["td3"]
    assert sw["fields"] == ["actor_lr", "critic_lr"] and sw["values"] == [1e-3, 3e-4] and sw["default"] == 1e-3
    np.testing.assert_allclose(np.asarray(sw["per_seed"]).ravel(), summary["final_eval_return"])
    np.testing.assert_allclose(sw["mean"], summary["final_eval_return"])  # one seed: the mean is the value
    md = open(paths["md"]).read()
    for text in ("## Hyperparameter sensitivity: final return against `lr`", "| td3 | 0.001 (default) | 1 |",
                 "| td3 | 0.0003 | 0.3 |", "td3: actor_lr, critic_lr", "no Gymnasium equivalent"):
        assert text in md, text
    with Image.open(paths["sweep"]) as im:
        assert im.size[0] > 500 and np.asarray(im.convert("L")).std() > 5
    # run again, the sweep run is reused; another grid in the same folder is refused
    sweep_dir = str(root / "sweep-lr" / "td3")
    again = dict(algo="td3", run_dir=sweep_dir, preset="cheap", num_seeds=1, seed=0, budget_s=None,
                 total_env_steps=1300, eval_every=None, checkpoint_every=5, retrain=False)
    assert training.train(**again, sweep="actor_lr+critic_lr=0.001,0.0003") == "reused" and len(calls) == 2
    with pytest.raises(ValueError, match="was trained with sweep='actor_lr\\+critic_lr=0.001,0.0003'"):
        training.train(**again, sweep="actor_lr+critic_lr=0.001,0.01")


@pytest.mark.parametrize("normalize_obs", [False, True])
def test_slimmed_run_evaluates_from_its_exported_policy(tmp_path, walker, normalize_obs):
    """`training.slim` keeps the actor parameters (policy.msgpack) and drops the checkpoint; loading agrees,
    with the observation statistics of `normalize_obs` too."""
    run_dir = str(tmp_path / "td3")
    ts = _fake_walker_run(run_dir, walker, normalize_obs=normalize_obs)
    assert ("obs_norm" in ts.agent.actor_params) == normalize_obs
    with pytest.raises(FileNotFoundError, match="not a finished run"):  # no metrics.csv yet
        training.slim(run_dir)
    with open(os.path.join(run_dir, "metrics.csv"), "w") as f:
        f.write("program,env_steps,wall_s,train_s,eval_return\nseed=0,1024,1.0,1.0,0.0\nseed=1,1024,1.0,1.0,0.0\n")
    assert run_folder.finished(run_dir)
    freed = training.slim(run_dir)
    assert freed > 0 and not os.path.exists(os.path.join(run_dir, "checkpoint"))
    assert run_folder.finished(run_dir) and not run_folder.resumable(run_dir)
    algo, config, env, params = policy_io.load_actor_params(run_dir)
    assert algo is td3 and env.observation_size == walker.observation_size
    for got, want in zip(jax.tree.leaves(params), jax.tree.leaves(ts.agent.actor_params), strict=True):
        np.testing.assert_array_equal(got, want)
    policy, p1 = policy_io.policy_from_params(algo, config, params, program=1)
    obs = jnp.ones((3, walker.observation_size))
    np.testing.assert_array_equal(policy(obs), td3.act(p1, obs, jax.random.PRNGKey(0), config, True))
    with pytest.raises(ValueError, match="out of range"):
        policy_io.policy_from_params(algo, config, params, program=2)
    # a policy file of another architecture is refused with a clear message
    with open(os.path.join(run_dir, "config.json")) as f:
        cfg = json.load(f)
    cfg["algo_config"]["hidden_sizes"] = [8, 8]
    with open(os.path.join(run_dir, "config.json"), "w") as f:
        json.dump(cfg, f)
    with pytest.raises(ValueError, match="policy.msgpack"):
        policy_io.load_actor_params(run_dir)


def test_gymnasium_stochastic_policy_is_keyed_and_zero_noise_is_deterministic(walker):
    config, policy, params = _untrained_td3(walker, key=4)

    def noisy(cfg):
        return jax.tree_util.Partial(lambda c, p, o, k: td3.act(p, o, k, c, False), cfg)

    det = gym_eval.evaluate_on_gymnasium(policy, params, 3, seed=2, max_steps=30)
    quiet = gym_eval.evaluate_on_gymnasium(noisy(config.replace(exploration_noise=0.0)), params, 3, seed=2,
                                           max_steps=30, key=jax.random.PRNGKey(0))
    # clip(mu + 0) = mu: the same episodes, up to float32 rounding of the actor in another compiled program
    np.testing.assert_array_equal(quiet.lengths, det.lengths)
    np.testing.assert_allclose(quiet.returns, det.returns, rtol=1e-5, atol=1e-4)
    loud = noisy(config.replace(exploration_noise=0.5))
    a = gym_eval.evaluate_on_gymnasium(loud, params, 3, seed=2, max_steps=30, key=jax.random.PRNGKey(0))
    b = gym_eval.evaluate_on_gymnasium(loud, params, 3, seed=2, max_steps=30, key=jax.random.PRNGKey(0))
    c = gym_eval.evaluate_on_gymnasium(loud, params, 3, seed=2, max_steps=30, key=jax.random.PRNGKey(1))
    np.testing.assert_array_equal(a.returns, b.returns)
    assert not np.array_equal(a.returns, det.returns) and not np.array_equal(a.returns, c.returns)
    with pytest.raises(ValueError, match="needs params, got params=None"):
        gym_eval.evaluate_on_gymnasium(loud, None, 2, key=jax.random.PRNGKey(0))


def test_policy_health_plays_each_program_both_ways(tmp_path, walker):
    from jaxrl_cc.bench import policy_health

    run_dir = str(tmp_path / "td3")
    ts = _fake_walker_run(run_dir, walker)
    out = policy_health.health(run_dir, episodes=2, steps=25, seed=7)
    assert [p["label"] for p in out["programs"]] == ["seed=0", "seed=1"]
    config = presets.algo_config("td3", "tiny")
    params1 = jax.tree.map(lambda x: np.asarray(x[1]), ts.agent.actor_params)
    direct = gym_eval.evaluate_on_gymnasium(jax.tree_util.Partial(policy_io.deterministic_act, config),
                                            params1, 2, 7, 25)
    p1 = out["programs"][1]
    np.testing.assert_array_equal(p1["deterministic"]["returns"], direct.returns)
    assert p1["mjx_last_eval"] == 0.0 and len(p1["stochastic"]["returns"]) == 2
    assert p1["stochastic"]["returns"] != p1["deterministic"]["returns"]  # exploration noise 0.1 moves it
    with pytest.raises(ValueError, match=r"episodes=0 is invalid; allowed: an int in 1\.\."):
        policy_health.health(run_dir, episodes=0)
