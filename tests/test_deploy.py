"""Policies that leave JAX: the ONNX and numpy exports of every actor (`jaxrl_cc.runs.export`) and the
JAX-free Gymnasium runner (`jaxrl_cc.deploy`).

Nothing here trains or compiles an MJX program: the actors are fresh networks with their weights
shaken (so that the actions reach tanh's and the clip's saturation) and random normalizer
statistics, and the run folders are built from the state's shapes with random weights (as in
tests/test_study_extras.py). The ONNX and numpy forward passes are float32 like XLA's; they may
sum a matrix product in another order, a difference of a few float32 ulps (observed <= 2e-6), so
actions must agree to 1e-5. The Gymnasium episodes are at most 60 steps of an untrained walker,
which falls within them. Cost: ~15 s on one core, of which ~5 s importing jax2onnx.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxrl_cc import algos, cli
from jaxrl_cc.evaluation import gym_eval
from jaxrl_cc.runs import export, policy_io, runner
from jaxrl_cc.training import presets
from jaxrl_cc.runs import folder as run_folder
from jaxrl_cc.deploy import play
from jaxrl_cc.deploy import policy as deployed
from jaxrl_cc.deploy import run as deploy_run
from jaxrl_cc.runs.spec import RunSpec
from tests.bad_values import script as _script
from tests.test_study_extras import _fake_walker_run

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
OBS, ACT = 17, 6
ACTORS = [  # (id, algo, preset, config changes): every actor, with and without a normalizer
    ("sac", "sac", "cheap", {}), ("sac-fast", "sac", "fast", {}), ("td3", "td3", "cheap", {}),
    ("td3-fast", "td3", "fast", {}), ("ddpg", "ddpg", "tiny", {}), ("ppo", "ppo", "cheap", {}),
    ("a2c", "a2c", "cheap", {}), ("ppo-raw-elu", "ppo", "cheap", {"normalize_observations": False, "activation": "elu"}),
    ("ppo-gelu", "ppo", "tiny", {"activation": "gelu"})]


def _shaken_actor(algo: str, preset: str, changes: dict, seed: int = 0):
    """`(config, actor params)` of a fresh actor, weights shaken, random normalizer statistics."""
    config = presets.algo_config(algo, preset).replace(**changes)
    init = presets.algo_module(algo).init  # jitted: the critics, which the actor does not need, are never computed
    params = jax.jit(lambda k: init(k, config, OBS, ACT).actor_params)(jax.random.PRNGKey(seed))
    rng = np.random.default_rng(seed)
    # a kernel [fan_in, fan_out] gets N(0, 1/fan_in): pre-activations of order 1, as in a trained actor
    params = jax.tree.map(lambda x: x + rng.standard_normal(x.shape).astype(np.float32)
                          * np.float32(x.shape[0] ** -0.5 if x.ndim == 2 else 0.1), params)
    stats = params.obs_norm if algos.get(algo).on_policy else params.get("obs_norm")
    if stats is not None:
        stats = stats._replace(var=jnp.asarray(rng.uniform(0.05, 4.0, OBS), jnp.float32))
        params = params._replace(obs_norm=stats) if algos.get(algo).on_policy else {**params, "obs_norm": stats}
    return config, params


@pytest.mark.parametrize("name,algo,preset,changes", ACTORS, ids=[a[0] for a in ACTORS])
def test_exported_actions_equal_the_jax_policy_on_10000_observations(name, algo, preset, changes):
    config, params = _shaken_actor(algo, preset, changes)
    normalized = export._normalizes(config)
    assert normalized == (preset == "fast" or (algos.get(algo).on_policy and "normalize_observations" not in changes))
    obs = (3.0 * np.random.default_rng(1).standard_normal((10_000, OBS))).astype(np.float32)
    want = np.asarray(jax.jit(lambda o: policy_io.deterministic_act(config, params, o))(obs))
    assert (np.abs(want) > 0.9).mean() > 0.01 and np.std(want) > 0.1  # saturating and spread: a test that can fail
    for fmt in ("onnx", "numpy"):
        got = export.deployable(config, params, OBS, fmt)(obs)
        assert got.shape == want.shape and got.dtype == np.float32
        np.testing.assert_allclose(got, want, atol=1e-5, rtol=0, err_msg=f"{name} {fmt}")
    one = export.deployable(config, params, OBS, "numpy")(obs[0])  # one observation, no batch axis
    np.testing.assert_allclose(one, want[0], atol=1e-5)


def test_a_normalizer_is_in_the_export():
    """The statistics change the action: an export without them would not pass the test above by luck."""
    config, params = _shaken_actor("td3", "fast", {})
    plain = {**params, "obs_norm": params["obs_norm"]._replace(var=jnp.ones(OBS), mean=jnp.zeros(OBS))}
    obs = np.random.default_rng(2).standard_normal((100, OBS)).astype(np.float32)
    a, b = (export.deployable(config, p, OBS, "onnx")(obs) for p in (params, plain))
    assert np.abs(a - b).max() > 0.05


# ------------------------------------------------------------------ run folders, the two command lines
def _fake_run(run_dir: str, algo: str, num_seeds: int = 2) -> None:
    """A PointMass `cheap` run folder of `algo` with random weights: config.json as the runner writes it, and a checkpoint."""
    plan = runner.resolve(RunSpec(algo=algo, preset="cheap", num_seeds=num_seeds, run_dir=run_dir))
    run_folder.write_config(plan.run_dir, plan.resolved)
    template = policy_io.state_template(plan.module, plan.config, plan.tc, plan.env, num_seeds)
    rng = np.random.default_rng(0)
    ts = jax.tree.map(lambda s: (0.5 * rng.standard_normal(s.shape)).astype(s.dtype) if jnp.issubdtype(s.dtype, jnp.floating)
                      else np.zeros(s.shape, s.dtype), template)
    if algos.get(algo).on_policy:  # statistics of something: a positive variance
        ts = ts.replace(agent=ts.agent.replace(obs_norm=ts.agent.obs_norm._replace(var=np.abs(ts.agent.obs_norm.var) + 0.5)))
    from jaxrl_cc.runs import checkpoint

    checkpoint.save_train_state(os.path.join(run_dir, "checkpoint"), ts, jax.random.PRNGKey(0),
                                meta={"chunks_done": 1, "train_s": 1.0, "wall_s": 1.0}, step=1)


@pytest.fixture(scope="module")
def folders(tmp_path_factory, walker):
    """Run folders shared by the tests below: PointMass SAC and PPO, and a Walker2d TD3 run with a normalizer."""
    root = tmp_path_factory.mktemp("deploy")
    for algo in ("sac", "ppo"):
        _fake_run(str(root / algo), algo)
    _fake_walker_run(str(root / "walker"), walker, normalize_obs=True)
    return root


def _export(argv: list[str]) -> int:
    return cli.script(_script("export").Args, _script("export").main, argv)


@pytest.mark.parametrize("algo", ["sac", "ppo"])
def test_export_writes_the_chosen_program_and_never_clobbers(folders, algo, capsys):
    run_dir = str(folders / algo)
    obs = np.random.default_rng(3).uniform(-2, 2, (500, 2)).astype(np.float32)
    for program, fmt in ((0, "onnx"), (1, "numpy")):
        assert _export([run_dir, "--format", fmt, "--program", str(program)]) == 0
        path = export.default_path(run_dir, fmt, program)
        assert os.path.basename(path) == ("policy.onnx" if program == 0 else "policy_program1.npz")
        policy = deployed.load(path)
        assert policy.meta["program"] == program and policy.meta["label"] == f"seed={program}"
        assert policy.meta["env"] == {"name": "point_mass", "gymnasium_id": None, "options": {}}
        assert policy.meta["observation"]["size"] == 2 and policy.meta["action"]["low"] == [-1.0, -1.0]
        want = np.asarray(policy_io.load_policy(run_dir, program)[0](obs))
        np.testing.assert_allclose(policy(obs), want, atol=1e-5)
    before = os.path.getmtime(os.path.join(run_dir, "policy.onnx"))
    capsys.readouterr()
    assert _export([run_dir, "--format", "onnx"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and "policy.onnx' exists: pass --overwrite" in err and err.count("\n") == 1
    assert os.path.getmtime(os.path.join(run_dir, "policy.onnx")) == before
    assert _export([run_dir, "--format", "onnx", "--overwrite"]) == 0
    assert not [f for f in os.listdir(run_dir) if f.endswith(".tmp")]


EXPORT_CASES = [
    (["{run}", "--program", "2"], r"--program 2 is out of range: this run has 2 program\(s\), 0\.\.1"),
    (["{run}", "--format", "tflite"], r"--format 'tflite' is not allowed: one of onnx, numpy, msgpack"),
    (["{run}", "--out", "x.npz"], r"--out 'x\.npz' must end with \.onnx for --format onnx"),
    (["{run}", "--out", "/nonexistent/p.onnx"], r"the folder '/nonexistent' does not exist"),
    (["{run}", "--format", "msgpack", "--out", "a.msgpack"], r"--out 'a\.msgpack' does not apply to --format msgpack"),
    (["{root}/nope"], r"run folder '.*nope' does not exist"),
    (["{run}"], r"'.*sac/policy\.onnx' exists: pass --overwrite to replace it, or --out another file"),
]


@pytest.mark.parametrize("argv,pattern", EXPORT_CASES)
def test_export_bad_input_is_one_line_and_exit_2(folders, argv, pattern, capsys):
    import re

    if argv == ["{run}"] and not os.path.exists(export.default_path(str(folders / "sac"), "onnx", 0)):
        assert _export([str(folders / "sac"), "--format", "onnx"]) == 0  # the file the case would clobber
        capsys.readouterr()
    argv = [a.format(run=str(folders / "sac"), root=str(folders)) for a in argv]
    assert _export(argv) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and re.search(pattern, err), err
    PRINTED.append(err.removeprefix("error: ").strip())


PRINTED: list[str] = []  # the lines the bad-input cases printed, for the docs check below


def test_gymnasium_return_through_the_files_equals_load_policy(folders, tmp_path):
    """Program 1 of a Walker2d run (normalizer included): the runner's episodes from policy.onnx and policy.npz
    equal `gym_eval`'s from `load_policy` for the same seeds, nominal and with the mass perturbed."""
    run_dir = str(folders / "walker")
    jax_policy, _ = policy_io.load_policy(run_dir, program=1)
    reference = gym_eval.evaluate_on_gymnasium(jax_policy, None, episodes=3, seed=4, max_steps=60)
    heavier = play.play(lambda o: np.asarray(jax_policy(o)), "Walker2d-v5", 3, seed=4, max_steps=60,
                        perturb={"mass": 1.25})
    assert reference.terminated.all() and np.ptp(reference.returns) > 0.1
    assert not np.allclose(heavier.returns, reference.returns)
    for fmt in ("onnx", "numpy"):
        assert _export([run_dir, "--format", fmt, "--program", "1"]) == 0
        path = export.default_path(run_dir, fmt, 1)
        for perturb, want in (([], reference), (["--perturb", "mass=1.25"], heavier)):
            out = deploy_run.main([path, "--episodes", "3", "--seed", "4", "--max-steps", "60", *perturb,
                                   "--json", str(tmp_path / "r.json")])
            assert out["env"] == "Walker2d-v5"  # from the metadata
            np.testing.assert_array_equal(out["lengths"], want.lengths)
            np.testing.assert_allclose(out["returns"], want.returns, rtol=1e-5)
            assert json.loads((tmp_path / "r.json").read_text())["returns"] == out["returns"]


def test_the_runner_imports_no_jax(folders):
    """The deploy path in a fresh process: loading and playing both files leaves jax, jaxlib and flax unimported."""
    run_dir = str(folders / "walker")
    for fmt in ("onnx", "numpy"):
        if not os.path.exists(export.default_path(run_dir, fmt, 0)):
            assert _export([run_dir, "--format", fmt]) == 0
    program = textwrap.dedent(f"""
        import sys
        from jaxrl_cc.deploy import run
        for path in {[export.default_path(run_dir, f, 0) for f in ("onnx", "numpy")]!r}:
            assert run.cli([path, "--episodes", "2", "--max-steps", "20", "--perturb", "friction=0.8"]) == 0
        loaded = sorted(m for m in ("jax", "jaxlib", "flax", "optax", "jaxrl_cc.runs.export") if m in sys.modules)
        print("LOADED", loaded)
    """)
    env = dict(os.environ, PYTHONPATH=ROOT + os.pathsep + os.environ.get("PYTHONPATH", ""))
    r = subprocess.run([sys.executable, "-c", program], cwd=ROOT, env=env, capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stdout + r.stderr
    assert "LOADED []" in r.stdout and r.stdout.count("mean return") == 2, r.stdout


RUNNER_CASES = [
    (["{root}/nope.onnx"], r"policy '.*nope\.onnx': '.*nope\.onnx' does not exist"),
    (["{root}/sac/config.json"], r"must be a \.onnx or \.npz file"),
    (["{root}/sac/policy.onnx"], r"--env is needed: the policy's env 'point_mass' follows no Gymnasium task"),
    (["{root}/sac/policy.onnx", "--env", "Walker9-v5"], r"--env 'Walker9-v5' is not a Gymnasium id"),
    (["{root}/walker/policy.onnx", "--env", "Hopper-v5"],
     r"--env 'Hopper-v5' has observation and action sizes \(11, 3\); the policy needs \(17, 6\)"),
    (["{root}/walker/policy.onnx", "--perturb", "mass=-1"], r"--perturb 'mass=-1' is not allowed: NAME=SCALE"),
    (["{root}/walker/policy.onnx", "--perturb", "gravity=2"], r"NAME one of mass, friction, actuator"),
    (["{root}/walker/policy.onnx", "--episodes", "0"], r"episodes=0 is invalid; allowed: an int in 1\.\.2147483647"),
    (["{root}/walker/policy.onnx", "--seed", "-1"], r"seed=-1 is invalid; allowed: an int in 0\.\.2147483647"),
    (["{root}/walker/policy.onnx", "--episodes", "abc"], r"argument --episodes: invalid int value: 'abc' \(see --help\)"),
]


@pytest.mark.parametrize("argv,pattern", RUNNER_CASES)
def test_runner_bad_input_is_one_line_and_exit_2(folders, argv, pattern, capsys):
    import re

    for run, fmt in (("sac", "onnx"), ("walker", "onnx")):
        if not os.path.exists(export.default_path(str(folders / run), fmt, 0)):
            assert _export([str(folders / run), "--format", fmt]) == 0
    capsys.readouterr()
    assert deploy_run.cli([a.format(root=str(folders)) for a in argv]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and re.search(pattern, err), err
    PRINTED.append(err.removeprefix("error: ").strip())


def test_every_documented_export_and_runner_message_is_printed():
    """docs/troubleshooting.md's rows for export.py and the deploy runner are lines the cases above printed."""
    from tests.test_bad_input import ELSEWHERE, doc_rows

    if len(PRINTED) < len(EXPORT_CASES) + len(RUNNER_CASES):
        pytest.skip("the bad-input cases did not all run in this process")
    for command, message, pattern in doc_rows():
        if command.startswith(ELSEWHERE):
            assert any(pattern.fullmatch(line) for line in PRINTED), f"no case prints {command}: {message}"


def test_perturb_scales_the_gymnasium_model_as_mjx_does():
    import gymnasium as gym

    env = gym.make("Walker2d-v5")
    model = env.unwrapped.model
    before = {f: np.array(getattr(model, f)) for f in ("body_mass", "body_inertia", "geom_friction", "actuator_gear")}
    play.perturb_model(model, play.parse_perturb(["mass=1.25", "friction=0.5", "actuator=2"]))
    for field, scale in (("body_mass", 1.25), ("body_inertia", 1.25), ("geom_friction", 0.5), ("actuator_gear", 2.0)):
        np.testing.assert_allclose(getattr(model, field), before[field] * scale)
    env.close()


@pytest.mark.slow
@pytest.mark.parametrize("algo", ["sac", "ppo"])
def test_a_trained_tiny_walker_run_round_trips(tmp_path, algo):
    """A real `tiny` Walker2d run (~1 min of CPU each): export, then the runner's returns equal load_policy's."""
    run_dir = str(tmp_path / algo)
    runner.train(RunSpec(algo=algo, preset="tiny", run_dir=run_dir, quiet=True))
    reference = gym_eval.evaluate_on_gymnasium(policy_io.load_policy(run_dir)[0], None, 3, seed=0, max_steps=300)
    assert export.export(run_dir, "onnx")[0].endswith("policy.onnx")
    out = deploy_run.main([os.path.join(run_dir, "policy.onnx"), "--episodes", "3", "--max-steps", "300"])
    np.testing.assert_array_equal(out["lengths"], reference.lengths)
    np.testing.assert_allclose(out["returns"], reference.returns, rtol=1e-5)


def test_the_deploy_page_runs(folders, tmp_path, monkeypatch):
    """docs/deploy.md: its ```python blocks and its export.py and jaxrl_cc.deploy.run command lines, on a copy
    of the Walker2d run (in place of the page's RUN_DIR) with no exported file yet."""
    import re
    import shutil

    from tests.test_readme import python_blocks

    run_dir = str(tmp_path / "run")
    shutil.copytree(folders / "walker", run_dir, ignore=shutil.ignore_patterns("policy*"))
    monkeypatch.chdir(tmp_path)
    with open(os.path.join(ROOT, "docs", "deploy.md"), encoding="utf-8") as f:
        page = f.read()
    commands = re.findall(r"^    python (experiments/export\.py|-m jaxrl_cc\.deploy\.run) (.*?)(?:\s+#.*)?$", page, re.M)
    assert [c[0] for c in commands] == ["experiments/export.py", "-m jaxrl_cc.deploy.run", "-m jaxrl_cc.deploy.run"]
    for command, args in commands:
        argv = args.replace("RUN_DIR", run_dir).split()
        assert (_export(argv) if command.startswith("experiments") else deploy_run.cli(argv)) == 0, args
    assert json.loads((tmp_path / "heavier.json").read_text())["perturb"] == {"mass": 1.25}
    blocks = python_blocks(page)
    assert len(blocks) == 2
    for i, block in enumerate(blocks):
        code = re.sub(r'^RUN_DIR = ".*"', f"RUN_DIR = {run_dir!r}", block, flags=re.M)
        assert code != block
        exec(compile(code, f"docs/deploy.md python block {i}", "exec"), {"__name__": f"deploy_block_{i}"})
