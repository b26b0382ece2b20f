"""Run-to-run determinism on the device: same seed, same bits? And what XLA's deterministic mode costs.

    python experiments/determinism.py --commit                                  # GPU: 4 short SAC runs -> benchmarks/determinism.json
    python experiments/determinism.py --preset cheap --out /tmp/det.json        # CPU smoke run (PointMass)
    python -m jaxrl_cc.bench determinism --preset cheap --out /tmp/det.json     # the same, by name

Trains the same configuration up to four times, each in a fresh process: runs A and B with the
default XLA flags, runs C and D with `--xla_gpu_deterministic_ops=true` added to `XLA_FLAGS`
(`--runs` picks which). Then it compares the whole final training state (parameters, optimizer
states, replay buffer, environment states, keys) leaf by leaf: A against B says whether a run
reproduces itself, C against D whether it does with deterministic kernels, A against C what
those kernels change. It also records every run's per-evaluation
returns and its env steps/s, so the cost of deterministic mode is a ratio measured in the same
command. A persistent compilation cache is shared by the runs with equal flags, so B does not
pay A's compilation again. On the CPU all four are expected to agree bit for bit
(`tests/test_train.py` checks that in-process). A run that fails is recorded (`status: error`, its
output's tail) and the command then exits with status 1 naming it; a run's bad input exits 2.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
from dataclasses import dataclass, field

import numpy as np
import tyro

from jaxrl_cc.runs import provenance
from jaxrl_cc.bench import common
from jaxrl_cc.bench.common import Output, bench_command, default_total_env_steps, raise_bad_input, raise_failures, write_json
from jaxrl_cc.envs.base import env_factory
from jaxrl_cc.envs.walker2d import DEFAULT_PHYSICS_PRECISION

DETERMINISTIC_FLAG = "--xla_gpu_deterministic_ops=true"
PAIRS = (("A", "B", "A_vs_B_same_flags"), ("C", "D", "C_vs_D_deterministic_ops_same_flags"),
         ("A", "C", "A_vs_C_deterministic_ops"))


@dataclass
class Args(Output):
    algo: str = "sac"
    env: str | None = None
    """the task (`jaxrl_cc.envs.make_env`'s names; default the preset's: PointMass for cheap, else Walker2d)"""
    preset: str = "default"
    total_env_steps: int | None = None
    """env steps per seed (default: the warm-up + 2 evaluation periods)"""
    num_seeds: int = 2
    """vmapped seeds of every run"""
    seed: int = 0
    eval_every: int | None = 102_400
    """transitions per seed between evaluations (None: the preset's)"""
    set: tyro.conf.UseAppendAction[list[str]] = field(default_factory=list)
    work_dir: str | None = None
    """where the run folders go (default: a fresh temporary folder)"""
    runs: tuple[str, ...] = ("A", "B", "C", "D")
    """which runs, in this order: A and B default flags, C and D deterministic ops"""
    child: str | None = None
    """internal: train one run into this folder and exit"""

    COMMITTED = "benchmarks/determinism.json"
    KINDS = {"total_env_steps": "count", "num_seeds": "count", "seed": "index", "eval_every": "count"}

    def check(self) -> None:
        """Distinct runs out of A-D and a known env, before JAX starts a backend or a work folder is made."""
        if not self.runs or len(set(self.runs)) != len(self.runs) or not set(self.runs) <= set("ABCD"):
            raise ValueError(f"runs={self.runs!r} is invalid; allowed: distinct names out of A, B, C, D")
        if self.env is not None:
            env_factory(self.env)  # the registry's error for an unknown name


def total_steps(args: Args) -> int:
    return args.total_env_steps or default_total_env_steps(args.algo, args.preset, args.eval_every)


def train_child(args: Args) -> None:
    from jaxrl_cc.runs import runner

    runner.run(algo=args.algo, env=args.env, preset=args.preset, num_seeds=args.num_seeds, seed=args.seed,
               total_env_steps=total_steps(args), eval_every=args.eval_every, set=args.set,
               run_dir=args.child, checkpoint=True, quiet=True)


def compare_states(dir_a: str, dir_b: str) -> dict:
    """Leaf-by-leaf comparison of two runs' final training states."""
    from jaxrl_cc.runs import policy_io

    *_, ts_a = policy_io.load_run(dir_a)
    *_, ts_b = policy_io.load_run(dir_b)
    import jax

    flat_a = jax.tree_util.tree_flatten_with_path(ts_a)[0]
    flat_b = jax.tree.leaves(ts_b)
    differing, actor_max = [], 0.0
    for (path, a), b in zip(flat_a, flat_b):
        a, b = np.asarray(a), np.asarray(b)
        if not np.array_equal(a, b, equal_nan=True):
            name = jax.tree_util.keystr(path)
            diff = (float(np.max(np.abs(a.astype(np.float64) - b.astype(np.float64))))
                    if np.issubdtype(a.dtype, np.number) else None)
            differing.append({"leaf": name, "max_abs_diff": diff})
            if "actor_params" in name and diff is not None:
                actor_max = max(actor_max, diff)
    return {"leaves": len(flat_b), "differing_leaves": len(differing), "identical": not differing,
            "actor_params_max_abs_diff": actor_max, "differing": differing[:40]}


def run_summary(run_dir: str) -> dict:
    with open(os.path.join(run_dir, "summary.json")) as f:
        s = json.load(f)
    return {k: s[k] for k in ("device", "env_steps_per_s_total", "compile_and_warmup_s", "train_s", "curve_env_steps",
                              "curve_eval_return", "final_eval_return_mean")}


def main(args: Args, argv: list[str], child_env: dict[str, str] | None = None) -> dict:
    """Train the runs (each in a fresh process started from `child_env`, default this process's
    environment) and compare them; the result is also written to `args.out`."""
    if args.child:
        train_child(args)
        return {}
    work = args.work_dir or tempfile.mkdtemp(prefix="determinism_")
    base_env = os.environ if child_env is None else child_env
    base_flags = base_env.get("XLA_FLAGS", "")
    det_flags = f"{base_flags} {DETERMINISTIC_FLAG}".strip()
    flag_sets = {"A": base_flags, "B": base_flags, "C": det_flags, "D": det_flags}
    runs = {r: flag_sets[r] for r in args.runs}
    result = {**provenance.record([sys.argv[0], *argv], device=False),  # the device: read from the runs
              "physics_precision": DEFAULT_PHYSICS_PRECISION,
              "args": {k: v for k, v in vars(args).items() if k != "child"},
              "total_env_steps_per_seed": total_steps(args), "xla_flags": runs, "runs": {}}
    for name, flags in runs.items():
        run_dir = os.path.join(work, name)
        cache = os.path.join(work, "jax_cache_" + ("det" if DETERMINISTIC_FLAG in flags else "default"))
        env = common.child_env(base_env, XLA_FLAGS=flags, JAX_COMPILATION_CACHE_DIR=cache)
        cmd = [*bench_command("determinism"), *argv, "--child", run_dir]
        proc = subprocess.run(cmd, env=env, capture_output=True, text=True)
        if proc.returncode != 0:
            raise_bad_input(proc)  # a run's bad input (exit 2) is the command's
            result["runs"][name] = {"status": "error", "stderr_tail": proc.stderr[-3000:]}
        else:
            result["runs"][name] = {"status": "ok", **run_summary(run_dir)}
            result["device"] = result["device"] or result["runs"][name]["device"]
        # compare as soon as a pair has finished, so a command cut off during C keeps A against B
        done = {k for k, r in result["runs"].items() if r["status"] == "ok"}
        for x, y, key in PAIRS:
            if name in (x, y) and {x, y} <= done:
                result[key] = compare_states(os.path.join(work, x), os.path.join(work, y))
        if name in ("A", "C") and {"A", "C"} <= done:
            result["deterministic_over_default_steps_per_s"] = (
                result["runs"]["C"]["env_steps_per_s_total"] / result["runs"]["A"]["env_steps_per_s_total"])
        write_json(args.out, result)
    print(json.dumps({k: v for k, v in result.items() if k.startswith(("A_vs", "C_vs", "deterministic_over"))
                      }, indent=1, default=str)[:4000])
    raise_failures(args.out, [f"run {k}: {r['stderr_tail'].strip().splitlines()[-1:]}" for k, r in result["runs"].items()
                              if r["status"] == "error"])
    return result


def cli(args: Args, argv: list[str]) -> dict:
    """The command line's `main`: `argv` are its arguments, passed on to the runs."""
    if args.child is not None:
        return main(args, argv)
    # the parent compares the runs' saved states between runs: with jax's default it would hold 75% of
    # the GPU's memory while its next child trains, so it allocates on demand; the runs keep the defaults
    env = dict(os.environ)
    os.environ["XLA_PYTHON_CLIENT_PREALLOCATE"] = "false"
    return main(args, argv, env)
