"""Every command line turns bad input into one line `error: ...` naming what was wrong, and exit code 2
(`jaxrl_cc.cli.run`, the path each script's `__main__` takes), never a traceback. docs/troubleshooting.md
lists the same inputs and messages. Nothing here compiles a training program: a resumed run's
checkpoint is checked against the state's shapes before anything compiles."""

import importlib.util
import json
import os
import sys

import jax
import pytest

from jaxrl_cc import checkpoint, cli, runner, runs
from jaxrl_cc.algos import td3
from jaxrl_cc.spec import RunSpec
from jaxrl_cc.train import make_train

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def _script(name: str):
    spec = importlib.util.spec_from_file_location(f"script_{name}", os.path.join(ROOT, "experiments", f"{name}.py"))
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # its dataclasses look their module up
    spec.loader.exec_module(module)
    return module


@pytest.fixture(scope="module")
def folders(tmp_path_factory):
    """Run folders that are wrong in one way each (config.json as a cheap SAC run writes it)."""
    root = tmp_path_factory.mktemp("bad")
    plan = runner.resolve(RunSpec(algo="sac", preset="cheap", num_seeds=1, run_dir=str(root / "no_ckpt")))
    runs.write_config(plan.run_dir, plan.resolved)
    # a TD3 state in the checkpoint of a SAC run (of the same sizes)
    other = str(root / "other_algo")
    os.makedirs(other)
    with open(os.path.join(other, runs.CONFIG), "w") as f:
        json.dump(plan.resolved, f)
    ts = make_train(td3, plan.env).init(jax.random.PRNGKey(0), td3.Config(hidden_sizes=(64, 64)), plan.tc)
    checkpoint.save_train_state(os.path.join(other, runs.CHECKPOINT), jax.tree.map(lambda x: x[None], ts),
                                jax.random.PRNGKey(0), meta={"chunks_done": 1, "train_s": 0.0, "wall_s": 0.0}, step=1)
    corrupt = root / "corrupt"
    corrupt.mkdir()
    (corrupt / runs.CONFIG).write_text('{"algo": "sac", ')
    (root / "a_file").write_text("")
    return root


CASES = [  # (script, argv with {root} for the folders, pattern the one line must contain)
    ("run", ["--resume", "{root}/nope"], r"run folder '.*/nope' does not exist"),
    ("run", ["--resume", "{root}/corrupt"], r"config\.json is not valid JSON"),
    ("run", ["--resume", "{root}/other_algo"], r"checkpoint leaf \['ts'\]\.agent\.actor_params.* has shape \(1, 2\) but the target expects \(1, 4\)"),
    ("run", ["--algo", "sac", "--preset", "cheap", "--devices", "5"], r"devices=5 is invalid; allowed: 'all' or an int in 1\.\.1"),
    ("run", ["--coordinator", "localhost:1234", "--num-processes", "2", "--process-id", "3"],
     r"process_id=3 is invalid; allowed: an int in 0\.\.1 \(--num-processes 2\)"),
    ("run", ["--coordinator", "localhost", "--num-processes", "2", "--process-id", "0"],
     r"coordinator='localhost' is invalid; allowed: HOST:PORT .*port in 1\.\.65535.* or 'auto'"),
    ("run", ["--num-processes", "2"], r"num_processes=2 needs --coordinator; allowed: --coordinator HOST:PORT"),
    ("run", ["--algo", "sac", "--preset", "cheap", "--run-dir", "{root}/a_file/run"], r"--run-dir '.*a_file/run' cannot be written \(Not a directory\)"),
    ("run", ["--algo", "sac", "--preset", "cheap", "--keep-checkpoints", "0"], r"keep_checkpoints=0 is invalid; allowed: an int in 1\.\.2147483647"),
    ("run", ["--algo", "sac", "--num-seeds", "0"], r"num_seeds=0 is invalid; allowed: an int in 1\.\.2147483647"),
    ("run", ["--algo", "td3", "--preset", "cheap", "--randomize", "wild"], r"--randomize 'wild' is not a preset; allowed: none, mild, strong"),
    ("run", ["--algo", "td3", "--preset", "cheap", "--randomize-range", "mass_scale=2:1"], r"--randomize-range: mass_scale=2:1 has low > high; allowed: LOW <= HIGH"),
    ("run", ["--algo", "td3", "--preset", "cheap", "--randomize-range", "gravity=1:2"], r"--randomize-range: unknown perturbation field 'gravity'; allowed: mass_scale, "),
    ("render", ["{root}/nope"], r"run folder '.*/nope' does not exist"),
    ("render", ["{root}/no_ckpt"], r"no checkpoint/ .* and no policy\.msgpack"),
    ("render", ["{root}/no_ckpt", "--perturbation", "gravity"], r"perturbation 'gravity'.*allowed"),
    ("policy_health", ["{root}/corrupt"], r"config\.json is not valid JSON"),
    ("compare", ["--runs", "{root}/nope"], r"'.*/nope' is not a finished run \(needs summary\.json"),
    ("bench", ["compile_time", "--algos", "nope"], r"unknown algo 'nope'"),
    ("run", ["--algo", "sac", "--preset", "cheap", "--impl", "warp"], r"--impl warp: env 'point_mass' has no MJX physics; allowed: --impl jax"),
    ("run", ["--algo", "sac", "--naconmax", "8"], r"Walker2d\(naconmax=8\) sizes MuJoCo Warp's buffers; it needs impl='warp'"),
    ("bench", ["determinism", "--env", "mars", "--work-dir", "{root}/det"], r"unknown env 'mars'; allowed: walker2d, "),
]


def _entry(name: str):
    if name == "bench":
        from jaxrl_cc.bench import __main__ as bench

        return bench.run
    if name == "policy_health":
        from jaxrl_cc.bench import policy_health

        return lambda argv: policy_health.main(__import__("tyro").cli(policy_health.Args, args=argv))
    return _script(name).main


@pytest.mark.parametrize("name, argv, pattern", CASES, ids=[f"{c[0]}:{' '.join(c[1])[:40]}" for c in CASES])
def test_bad_input_exits_2_with_one_line(folders, capsys, name, argv, pattern):
    import re

    argv = [a.format(root=folders) for a in argv]
    assert cli.run(_entry(name), argv) == cli.BAD_INPUT
    err = capsys.readouterr().err
    assert err.startswith("error: ") and err.count("\n") == 1 and "Traceback" not in err, err
    assert re.search(pattern, err), err
