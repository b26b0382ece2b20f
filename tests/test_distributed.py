"""One run over two processes (`jaxrl_cc.runs.distributed`): 2 processes x 2 CPU devices, joined on localhost.

This file runs as a script in fresh interpreters with forced CPU devices:

1. `single`: one process of 4 devices trains the reference run R (PPO on PointMass, 2 seeds x 2
   learning rates, one program per device, a checkpoint after each of its 2 evaluation periods;
   PPO's programs compile in half the time of SAC's, and the multi-process path does not depend on
   the algorithm);
2. `pair` (2 processes of 2 devices, `--coordinator localhost:PORT`), started beside `single`:
   trains the same run M from scratch, then, once R is done, resumes a copy of R cut back to its
   first checkpoint (saved by 1 process, restored into 2);
3. `single` again, once the pair is done: resumes a copy of M cut back to its first checkpoint (saved
   by 2 processes, restored into 1), in the process that trained R (one interpreter start fewer).

Exactness: in every launch each device trains one program, the same batch-1 computation (as in
tests/test_sharding.py, where 4 sharded seeds equal 4 separate runs bit for bit), and the keys do
not depend on the placement; so M equals R bit for bit, and each resumed run equals the run it
was cut from. The final states are read back here, in pytest's one-device process, with
`policy_io.load_run` (what the study and the evaluation scripts read), whatever topology wrote them.
"""

from __future__ import annotations

import json
import os
import pathlib
import re
import shutil
import socket
import subprocess
import sys
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
# the run, tiny: 2 seeds x 2 learning rates (4 programs: keys and swept configs both sharded), 2 evaluation
# periods of 4 rollouts of 8 steps x 4 envs per program
RUN = ["--algo", "ppo", "--env", "point_mass", "--preset", "tiny", "--num-seeds", "2", "--sweep", "lr=3e-4,1e-3",
       "--devices", "all", "--total-env-steps", "256", "--eval-every", "128", "--num-envs", "4",
       "--rollout-length", "8", "--checkpoint-every", "1"]
GLOO_LOG = re.compile(r"\[Gloo\]|is connected to \d+ peer ranks")  # what gloo prints, whole or in pieces
TIMEOUT_S = 240  # for the processes of a launch together; each takes 10 to 30 s on 2 cores
READY = "R_part.ready"  # written once R_part exists: the pair then resumes it
R_DONE = "R.done"  # written by `single` once R is trained
M_READY = "M_part.ready"  # written once M_part exists: `single` then resumes it


def _await(path: str) -> None:
    """Wait (TIMEOUT_S at most) for the file `path` that the test writes."""
    deadline = time.time() + TIMEOUT_S
    while not os.path.exists(path) and time.time() < deadline:
        time.sleep(0.05)


def _run_script():
    import importlib.util

    spec = importlib.util.spec_from_file_location("experiments_run", os.path.join(ROOT, "experiments", "run.py"))
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


# --------------------------------------------------------------------------- the subprocesses


def _pair_errors(cluster: list[str]) -> dict:
    """What a run over 2 processes refuses (nothing compiles): a subset of the devices, env sharding."""
    import tyro

    from jaxrl_cc.runs import runner
    from jaxrl_cc.runs.spec import RunSpec

    out = {}
    for name, args in {"devices": [*RUN, "--devices", "2"], "shard_envs": [*RUN, "--shard-envs"]}.items():
        try:
            runner.resolve(tyro.cli(RunSpec, args=[*args, *cluster]).validate())
            out[name] = None
        except ValueError as err:
            out[name] = str(err)
    return out


def _child(mode: str, out: str, port: str = "", process_id: str = "") -> None:
    import jax

    run = _run_script()
    result: dict = {}
    if mode == "single":
        result["R"] = run.main([*RUN, "--run-dir", os.path.join(out, "R")])
        open(os.path.join(out, R_DONE), "w").close()
        _await(os.path.join(out, M_READY))
        result["M_part"] = run.main(["--resume", os.path.join(out, "M_part"), "--devices", "all"])
    elif mode == "pair":
        cluster = ["--coordinator", f"localhost:{port}", "--num-processes", "2", "--process-id", process_id]
        result["M"] = run.main([*RUN, *cluster, "--run-dir", os.path.join(out, "M")])
        result["errors"] = _pair_errors(cluster)
        _await(os.path.join(out, READY))
        result["R_part"] = run.main(["--resume", os.path.join(out, "R_part"), "--devices", "all", *cluster])
        result["local_devices"] = [d.id for d in jax.local_devices()]
    result.update(process_index=jax.process_index(), process_count=jax.process_count(), devices=len(jax.devices()))
    with open(os.path.join(out, f"{mode}{process_id}.json"), "w") as f:
        json.dump(result, f, indent=1, default=str)


if __name__ == "__main__":
    _child(*sys.argv[1:])
    sys.exit(0)


# --------------------------------------------------------------------------- the tests

import numpy as np  # noqa: E402
import pytest  # noqa: E402


def _env(devices: int) -> dict:
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([ROOT, os.environ.get("PYTHONPATH", "")]))
    env["XLA_FLAGS"] = f"{env.get('XLA_FLAGS', '')} --xla_force_host_platform_device_count={devices}".strip()
    env["JAX_PLATFORMS"] = "cpu"
    return env


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("localhost", 0))
        return s.getsockname()[1]


def _start(args: list[str], devices: int, logs: pathlib.Path) -> subprocess.Popen:
    """This file as a script with `args`; its stdout and stderr go to files in `logs` (a pipe that
    nobody reads while another process is awaited could fill and block it)."""
    name = "-".join(args[:1] + args[3:])
    with open(logs / f"{name}.out", "w") as out, open(logs / f"{name}.err", "w") as err:
        return subprocess.Popen([sys.executable, os.path.abspath(__file__), *args], env=_env(devices), text=True,
                                stdout=out, stderr=err)


def _wait(procs: list[subprocess.Popen], deadline: float, logs: pathlib.Path) -> list[str]:
    """The stdout of each process once it exits with code 0 before `deadline` (perf_counter)."""
    outputs = []
    for p in procs:
        p.wait(timeout=max(1.0, deadline - time.perf_counter()))
        name = "-".join(p.args[2:3] + p.args[5:])
        stdout, stderr = ((logs / f"{name}.{ext}").read_text() for ext in ("out", "err"))
        assert p.returncode == 0, f"{p.args[2:]} exited {p.returncode}:\n{stdout[-2000:]}\n{stderr[-4000:]}"
        outputs.append(stdout)
    return outputs


def _until(marker: pathlib.Path, proc: subprocess.Popen, deadline: float, logs: pathlib.Path) -> None:
    """Wait for `proc` to write `marker`, before `deadline` (perf_counter); a process that exits first
    fails with its output."""
    while not marker.exists() and proc.poll() is None and time.perf_counter() < deadline:
        time.sleep(0.05)
    if not marker.exists():
        if proc.poll() is not None:
            _wait([proc], deadline, logs)  # fails on a non-zero exit code, with the output
        raise AssertionError(f"{proc.args[2:]} wrote no {marker.name}")


def _cut_back(full: str, part: str, step: int) -> None:
    """`part`: a copy of the run folder `full` as it stood once checkpoint step `step` was written."""
    from jaxrl_cc.runs import checkpoint, folder as runs

    shutil.copytree(full, part)
    os.remove(os.path.join(part, runs.SUMMARY))
    for later in checkpoint.steps(os.path.join(part, runs.CHECKPOINT)):
        if later > step:
            shutil.rmtree(os.path.join(part, runs.CHECKPOINT, str(later)))


@pytest.fixture(scope="module")
def launched(tmp_path_factory):
    """`single` and `pair` side by side (module docstring), every process killed past `TIMEOUT_S`."""
    out, port = tmp_path_factory.mktemp("distributed"), str(_free_port())
    logs = tmp_path_factory.mktemp("logs")
    t0 = time.perf_counter()
    procs = [_start(["single", str(out)], 4, logs)]
    try:
        procs += [_start(["pair", str(out), port, str(i)], 2, logs) for i in (0, 1)]
        _until(out / R_DONE, procs[0], t0 + TIMEOUT_S, logs)
        _cut_back(str(out / "R"), str(out / "R_part"), step=1)
        (out / READY).touch()
        pair = _wait(procs[1:], t0 + TIMEOUT_S, logs)
        print(f"single and pair: {time.perf_counter() - t0:.1f} s")
        _cut_back(str(out / "M"), str(out / "M_part"), step=1)
        (out / M_READY).touch()
        _wait(procs[:1], time.perf_counter() + TIMEOUT_S, logs)
        print(f"all: {time.perf_counter() - t0:.1f} s")
    finally:
        for p in procs:
            if p.poll() is None:
                p.kill()
                p.wait()
    results = {name: json.loads((out / f"{name}.json").read_text()) for name in ("single", "pair0", "pair1")}
    return out, results, pair


def _same_state(a: str, b: str) -> int:
    """Assert the final train states of two run folders are equal bit for bit; the number of leaves."""
    import jax

    from jaxrl_cc.runs import policy_io

    *_, ts_a = policy_io.load_run(a)
    *_, ts_b = policy_io.load_run(b)
    paths = jax.tree_util.tree_flatten_with_path(ts_a)[0]
    for (path, x), y in zip(paths, jax.tree.leaves(ts_b)):
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y), err_msg=jax.tree_util.keystr(path))
    return len(paths)


def _same_rows(a: str, b: str) -> None:
    from jaxrl_cc.runs import folder as runs

    rows_a, rows_b = runs.read_metrics(a), runs.read_metrics(b)
    assert len(rows_a) == len(rows_b) == 2 * 4  # 2 evaluation periods x 4 programs
    assert rows_a[3]["program"] == "seed=1,lr=0.001"
    for key in ("program", "sweep_value", "env_steps", "eval_return", "eval_length", "policy_loss", "value_loss",
                "entropy"):
        assert [r[key] for r in rows_a] == [r[key] for r in rows_b], key


def test_two_processes_train_what_one_process_trains_bit_for_bit(launched):
    out, results, _ = launched
    assert _same_state(str(out / "R"), str(out / "M")) > 10
    _same_rows(str(out / "R"), str(out / "M"))
    r, m = results["single"]["R"], results["pair0"]["M"]
    assert m["final_eval_return"] == r["final_eval_return"] and len(set(m["final_eval_return"])) == 4  # programs differ
    assert (r["num_processes"], r["num_devices"], r["state_devices"]) == (1, 4, [0, 1, 2, 3])
    assert (m["num_processes"], m["num_devices"], m["sharded_axis"]) == (2, 4, "programs")
    assert m["state_devices"] == sorted(results["pair0"]["local_devices"] + results["pair1"]["local_devices"])
    assert results["pair1"]["M"]["final_eval_return"] == r["final_eval_return"]  # every process gathered all
    assert results["pair0"]["local_devices"] != results["pair1"]["local_devices"]
    assert [results[p]["process_index"] for p in ("pair0", "pair1")] == [0, 1]
    assert {results[p]["process_count"] for p in ("pair0", "pair1")} == {2}


def test_only_process_0_writes_and_prints(launched):
    from jaxrl_cc.runs import folder as runs

    out, _, (stdout0, stdout1) = launched
    text = " ".join(stdout0.split())  # rich wraps lines at its console's width
    assert text.count("final eval return") == 2 and "4 devices of 2 processes (cpu)" in text  # M, R_part
    # gloo's C++ library logs its connections itself, from several threads: their lines may interleave
    printed = [line for line in stdout1.splitlines() if line.strip() and not GLOO_LOG.search(line)]
    assert printed == [], stdout1
    cfg = runs.read_config(str(out / "M"))
    assert cfg["placement"]["num_processes"] == 2 and len(cfg["placement"]["devices"]) == 4
    assert runs.finished(str(out / "M")) and os.path.isfile(out / "M" / runs.CURVE)
    # orbax's layout: each process wrote its own shards of the checkpoint (ocdbt.process_I)
    state = out / "M" / runs.CHECKPOINT / "2" / "state"
    assert all(os.listdir(state / f"ocdbt.process_{i}" / "d") for i in (0, 1))
    if os.path.isdir(out / "M" / runs.TENSORBOARD):  # one events file: one writer
        assert len(os.listdir(out / "M" / runs.TENSORBOARD)) == 1
    assert runs.read_curves(str(out / "M"))["env_steps"] == [128, 256]  # the study reads it as any run


def test_saved_by_two_processes_resumes_in_one(launched):
    out, results, _ = launched
    assert results["single"]["process_count"] == 1
    _same_state(str(out / "M"), str(out / "M_part"))
    _same_rows(str(out / "M"), str(out / "M_part"))
    assert results["single"]["M_part"]["final_eval_return"] == results["pair0"]["M"]["final_eval_return"]


def test_saved_by_one_process_resumes_in_two(launched):
    out, results, _ = launched
    _same_state(str(out / "R"), str(out / "R_part"))
    _same_rows(str(out / "R"), str(out / "R_part"))
    assert results["pair0"]["R_part"]["num_processes"] == 2
    assert results["pair0"]["R_part"]["final_eval_return"] == results["single"]["R"]["final_eval_return"]


def test_a_run_over_processes_refuses_a_subset_of_devices_and_env_sharding(launched):
    errors = launched[1]["pair0"]["errors"]
    assert errors["devices"] and "devices=2 is invalid; allowed: 'all' or 4 (a run over 2 processes" \
        in errors["devices"]
    assert errors["shard_envs"] and "--shard-envs is not supported across 2 processes" in errors["shard_envs"]
