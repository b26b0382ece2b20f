"""Train an agent on MJX Walker2d-v5 (or the cheap PointMass task), many seeds in one program.

    python experiments/run.py --algo sac                       # GPU default: 5M steps per seed
    python experiments/run.py --algo td3 --num-seeds 5
    python experiments/run.py --algo sac --preset tiny         # ~2-3 minutes on a 2-core CPU (compiling)
    python experiments/run.py --algo sac --sweep actor_lr=1e-4,3e-4,1e-3 --num-seeds 3
    python experiments/run.py --algo sac --set gamma=0.98 --set tau=0.01
    python experiments/run.py --algo sac --num-seeds 8 --devices all    # seeds sharded over every GPU
    python experiments/run.py --algo ppo --devices all --shard-envs     # one PPO run, envs sharded

Writes RUN_DIR/{config.json, metrics.csv, learning_curve.png, summary.json, checkpoint/}
and TensorBoard events when tensorboardX is installed.
"""

from __future__ import annotations

import dataclasses
import sys
from dataclasses import dataclass, field
from typing import Literal

import tyro

from jaxrl_cc import runner


@dataclass
class Args:
    algo: Literal["sac", "td3", "ddpg", "ppo", "a2c"] = "sac"
    """algorithm"""
    preset: Literal["default", "tiny", "cheap"] = "default"
    """default: Walker2d on one GPU; tiny: ~1 minute on a CPU; cheap: PointMass learning check"""
    num_seeds: int = 1
    """independent seeds trained together with jax.vmap"""
    seed: int = 0
    """first seed; seeds are seed, seed+1, ..."""
    total_env_steps: int | None = None
    """override: environment transitions per seed"""
    num_envs: int | None = None
    """override: parallel training environments per seed"""
    updates_per_step: int | None = None
    """override: gradient updates per vectorized environment step"""
    batch_size: int | None = None
    """override: minibatch size"""
    buffer_size: int | None = None
    """override: replay capacity per seed"""
    rollout_length: int | None = None
    """override (ppo/a2c): steps per environment per update"""
    eval_every: int | None = None
    """override: transitions between evaluations"""
    set: list[str] = field(default_factory=list)
    """algorithm hyperparameters, FIELD=VALUE (repeatable), e.g. --set actor_lr=1e-3"""
    sweep: str | None = None
    """FIELD=V1,V2,... : train every value (x num_seeds) in the same vmapped program"""
    run_dir: str | None = None
    """output folder (default runs/ALGO-PRESET-TIMESTAMP)"""
    checkpoint: bool = True
    """save the whole final training state with orbax"""
    resume: str | None = None
    """continue the run in this folder from its last checkpoint (optionally with a larger --total-env-steps)"""
    checkpoint_every: int = 5
    """evaluations between periodic checkpoints (one is always written at the end)"""
    devices: str = "1"
    """'all' or N: shard the programs (seeds x sweep values, a multiple of the device count) over the first N devices"""
    shard_envs: bool = False
    """(ppo/a2c) shard each program's environments over --devices instead, gradients averaged across devices"""
    physics_precision: Literal["highest", "default"] = "highest"
    """Walker2d's physics: highest (true float32 matrix products, Gymnasium's error on every backend) or
    default (the backend's own precision, TF32 on tensor-core GPUs: faster, ~0.1 max obs error per step)"""
    time_budget_s: float | None = None
    """wall-clock budget after compiling: stop before an evaluation period that would end past it"""
    stop_at_return: float | None = None
    """stop after the first evaluation whose mean return over all programs is at least this"""
    stop_at_wall_s: float | None = None
    """stop after the first evaluation at least this many seconds into the run's training clock,
    which --resume carries on: T seconds of training in all, over several processes"""
    video: bool = False
    """at the end, render the first program's deterministic policy (RUN_DIR/videos: GIF/MP4 + filmstrip)"""


def main(argv: list[str] | None = None) -> dict:
    args = tyro.cli(Args, args=argv)
    overrides = {f.name: getattr(args, f.name) for f in dataclasses.fields(Args) if f.name != "video"}
    if args.video and not args.checkpoint:
        raise ValueError("--video renders from the run's checkpoint; drop --no-checkpoint")
    summary = runner.run(**overrides)
    if args.video:
        from jaxrl_cc import render

        result = render.render_run(summary["run_dir"], program=0)
        summary["video"], summary["filmstrip"] = result.video, result.filmstrip
        print(f"video: {result.video}\nfilmstrip: {result.filmstrip}")
    return summary


if __name__ == "__main__":
    try:
        main()
    except (ValueError, TypeError) as err:  # configuration errors: one clear line, no traceback
        print(f"error: {err}", file=sys.stderr)
        sys.exit(2)
