"""Run GPU stages (`jaxrl_cc.bench.stages`) one after another within one deadline, writing under $OUT.

    OUT=/tmp/out python -m jaxrl_cc.bench.launch train_ppo study_eval
    OUT=/tmp/out python -m jaxrl_cc.bench.launch fast FAST_ALGOS=sac FAST_S=200 --deadline-s 590

`KEY=VALUE` among the stage names sets an option of every named stage that has it (else the environment
variable KEY, else its default: `python -m jaxrl_cc.bench stages` lists them). Each step runs under a
timeout of the least of its stage's budget and what is left of `--deadline-s` (less 15 s to hand the
files back), its output in its log under $OUT; a step that fails or runs out of time does not stop the
others (each prints `STAGE rc N`; 124 for a timeout). $OUT/gpu.txt records the GPU and the packages.
A bad stage name or option prints one line and exits with 2, before anything runs.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import tarfile
import time
from dataclasses import dataclass
from importlib import metadata

from jaxrl_cc.bench import stage_actions, stages

HAND_BACK_S = 15  # kept from the deadline for the files to come back
PACKAGES = ("jax", "jaxlib", "flax", "optax", "mujoco", "mujoco-mjx", "brax", "orbax-checkpoint")
CACHE_FILE_MAX = 15_000_000  # a returned file's limit, with room


@dataclass
class Args:
    """The launcher's command line."""

    stages: tuple[str, ...]
    """stage names, and KEY=VALUE options among them"""
    deadline_s: int = 590
    """the seconds all the stages share (the device's command limit, less a margin)"""
    spent_s: float = 0.0
    """seconds already spent before the launcher started (the wheel install), counted against the deadline"""
    out: str | None = None
    """the folder for the files (default $OUT)"""
    save_jax_cache: bool = False
    """at the end, the compilation cache as $OUT/jax_cache.tgz where it is small enough to come back"""


def split_options(tokens: tuple[str, ...]) -> tuple[list[str], dict[str, str]]:
    """The stage names and the KEY=VALUE options among `tokens`."""
    names = [t for t in tokens if "=" not in t]
    return names, dict(t.split("=", 1) for t in tokens if "=" in t)


def machine_record() -> str:
    """The GPU (nvidia-smi) and the versions of the packages the figures depend on, as text."""
    lines = []
    for query in (["-L"], ["--query-gpu=name,memory.total,driver_version", "--format=csv"]):
        try:
            lines.append(subprocess.run(["nvidia-smi", *query], capture_output=True, text=True, timeout=30, check=False).stdout.strip())
        except (OSError, subprocess.TimeoutExpired) as err:
            lines.append(f"nvidia-smi: {err}")
    for name in PACKAGES:
        try:
            lines.append(f"Name: {name}\nVersion: {metadata.version(name)}")
        except metadata.PackageNotFoundError:
            lines.append(f"Name: {name}\nVersion: not installed")
    return "\n".join(lines) + "\n"


def substitute(text: str, out: str) -> str:
    return text.replace("$OUT", out)


def run_step(step: stages.Step, ctx: stage_actions.Context, cap_s: int) -> int | str:
    """Run `step`'s actions and process under a timeout of min(cap_s, what is left): its exit status (124 for
    a timeout), or why it was skipped."""
    limit = int(min(cap_s, ctx.left()))
    if limit < step.min_s:
        return f"skipped: {max(limit, 0)} s left"
    env = dict(os.environ, **dict(step.env))
    try:
        for name, *params in step.before:
            env.update(stage_actions.ACTIONS[name](ctx, *(substitute(p, ctx.out) for p in params)) or {})
    except stage_actions.Skip as why:
        return f"skipped: {why}"
    rc: int | str = 0
    if step.args:
        rc = start(step, ctx.out, env, int(min(cap_s, ctx.left())))
    for name, *params in step.after:
        stage_actions.ACTIONS[name](ctx, *(substitute(p, ctx.out) for p in params))
    return rc


def start(step: stages.Step, out: str, env: dict[str, str], limit: int) -> int | str:
    """`python3 ARGS` of `step` with its output in its log: its exit status within `limit` seconds (124 and
    the process group stopped when it runs over), or its pid when detached."""
    argv = [sys.executable, *(substitute(a, out) for a in step.argv(limit))]
    with open(substitute(step.log, out) or os.devnull, "w") as log:
        proc = subprocess.Popen(argv, stdout=log, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL, env=env,
                                start_new_session=True)
    if step.detach:
        with open(os.path.join(os.path.dirname(substitute(step.log, out)), "pid"), "w") as f:
            f.write(str(proc.pid))
        return f"started (pid {proc.pid})"
    try:
        return proc.wait(timeout=max(limit, 1))
    except subprocess.TimeoutExpired:
        for sig, wait_s in ((signal.SIGTERM, 10), (signal.SIGKILL, None)):
            try:
                os.killpg(proc.pid, sig)
                proc.wait(timeout=wait_s)
                break
            except (ProcessLookupError, subprocess.TimeoutExpired):
                continue
        return 124


def save_cache(out: str) -> None:
    """The compilation cache folder as $OUT/jax_cache.tgz, where it comes back (under the file limit)."""
    folder = os.environ.get("JAX_COMPILATION_CACHE_DIR")
    if folder and os.path.isdir(folder):
        with tarfile.open("/tmp/jax_cache.tgz", "w:gz") as tar:
            tar.add(folder, arcname=".")
        if os.path.getsize("/tmp/jax_cache.tgz") < CACHE_FILE_MAX:
            stage_actions.copy(stage_actions.Context(out, lambda: 0), "/tmp/jax_cache.tgz", os.path.join(out, "jax_cache.tgz"))


def tails(out: str, lines: int = 5) -> str:
    """The last `lines` lines of each log under `out`."""
    text = []
    for name in sorted(n for n in os.listdir(out) if n.endswith(".log")):
        with open(os.path.join(out, name), errors="replace") as f:
            text.append(f"==> {name} <==\n" + "".join(f.readlines()[-lines:]))
    return "\n".join(text)


def main(argv: list[str] | None = None) -> list[tuple[str, int | str]]:
    """Parse the command line, run each stage's steps within the deadline; each step's (stage, outcome)."""
    import tyro

    from jaxrl_cc import cli

    args = cli.parse(Args, argv, config=(tyro.conf.PositionalRequiredArgs,))
    names, given = split_options(args.stages)
    planned = stages.plan(names, given, os.environ)
    out = args.out or os.environ.get("OUT")
    if not out or not os.path.isdir(out):
        raise ValueError(f"the output folder {out!r} is invalid; allowed: an existing folder (--out or $OUT)")
    begun = time.monotonic() - args.spent_s
    ctx = stage_actions.Context(out, lambda: args.deadline_s - (time.monotonic() - begun) - HAND_BACK_S)
    with open(os.path.join(out, "gpu.txt"), "w") as f:
        f.write(machine_record())
    outcomes = []
    for stage, steps in planned:
        for step in steps:
            outcome = run_step(step, ctx, stage.budget_s)
            print(f"{stage.name} rc {outcome}" if isinstance(outcome, int) else f"{stage.name} {outcome}", flush=True)
            outcomes.append((stage.name, outcome))
    if args.save_jax_cache:
        save_cache(out)
    print(tails(out))
    return outcomes


if __name__ == "__main__":
    from jaxrl_cc import cli

    sys.exit(cli.run(main))
