"""`RunSpec`: one validated, serializable description of a training run.

    spec = RunSpec(algo="sac", num_seeds=5, stop_at_return=4500)
    summary = jaxrl_cc.runner.train(spec)

`experiments/run.py` parses exactly these fields (`tyro.cli(RunSpec)`); `config.json` records the
spec (`"args"`), and `--resume RUN_DIR` reads it back. What the spec resolves to (the algorithm
and train configs, the env and its options, the programs' labels) is `jaxrl_cc.runner.Plan`.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any, Literal

import tyro


def check_seconds(name: str, value: Any) -> None:
    """Raise unless `value` is None or a positive finite number of seconds (bools refused)."""
    if value is not None and (isinstance(value, bool) or not isinstance(value, (int, float))
                              or not 0 < value < float("inf")):
        raise ValueError(f"{name} must be a positive finite number of seconds or None, got {value!r}")


@dataclass(frozen=True)
class RunSpec:
    """What to train, on what, how many, when to stop and what to write."""

    algo: str = "sac"
    """algorithm, a name of the jaxrl_cc.algos registry: sac, td3, ddpg, ppo, a2c, or one registered"""
    preset: Literal["default", "tiny", "cheap", "fast"] = "default"
    """default: Walker2d on one GPU; tiny: a CPU smoke run; cheap: PointMass learning check; fast: the
    large-batch FastTD3/FastSAC recipe (off-policy) on one GPU"""
    env: str | None = None
    """environment (jaxrl_cc.envs registry); default: the preset's (walker2d, or point_mass for cheap)"""
    physics_precision: Literal["highest", "default"] = "highest"
    """MJX envs' physics: highest (true float32 matrix products, Gymnasium's error on every backend) or
    default (the backend's own precision, TF32 on tensor-core GPUs: faster, ~0.1 max obs error per step)"""
    impl: Literal["jax", "warp"] | None = None
    """MJX envs' physics implementation: jax (differentiable, any backend) or warp (MuJoCo Warp's kernels, needs
    warp-lang); default: the task's, the one that conforms to MuJoCo (Ant, Humanoid: warp; the others: jax)"""
    naconmax: int | None = None
    """--impl warp: contacts allocated for all the worlds a program steps (default: the env's)"""
    njmax: int | None = None
    """--impl warp: constraint rows per world (default: the env's)"""
    num_seeds: int = 1
    """independent seeds trained together with jax.vmap"""
    seed: int = 0
    """first seed; seeds are seed, seed+1, ..."""
    total_env_steps: int | None = None
    """override: environment transitions per seed"""
    num_envs: int | None = None
    """override: parallel training environments per seed"""
    updates_per_step: int | None = None
    """override (off-policy): gradient updates per vectorized environment step"""
    batch_size: int | None = None
    """override (off-policy): minibatch size"""
    buffer_size: int | None = None
    """override (off-policy): replay capacity per seed"""
    rollout_length: int | None = None
    """override (ppo/a2c): steps per environment per update"""
    eval_every: int | None = None
    """override: transitions between evaluations"""
    eval_in_loop: bool = False
    """step the evaluation episodes as extra rows of the training chunks (jaxrl_cc.inloop_eval) instead of
    pausing training to evaluate after each one; a result arrives `eval_cohorts` chunks after its parameters,
    and the final parameters get one separate evaluation at the end"""
    set: tyro.conf.UseAppendAction[tuple[str, ...]] = field(default_factory=tuple)
    """algorithm hyperparameters, FIELD=VALUE, one per --set (repeat it), e.g. --set actor_lr=1e-3 --set layer_norm=true"""
    sweep: str | None = None
    """FIELD=V1,V2,... (or FIELD1+FIELD2=V1,...): train every value (x num_seeds) in the same vmapped program"""
    randomize: str | None = None
    """domain randomization: every training env draws its perturbation at every reset from a preset's ranges,
    mild or strong (jaxrl_cc.randomize; evaluations stay nominal); none: no randomization"""
    randomize_range: tyro.conf.UseAppendAction[tuple[str, ...]] = field(default_factory=tuple)
    """a range FIELD=LOW:HIGH to randomize (repeat it), on top of --randomize's or alone, e.g. mass_scale=0.5:1.5
    or body_mass[1]=0.1:5.0 (absolute kg of body 1); see docs/training.md#domain-randomization"""
    randomize_fields: int | None = None
    """ranges drawn at each reset, chosen uniformly (the others nominal); default: the preset's (strong: 1), or all"""
    devices: str = "1"
    """'all' or N: shard the programs (seeds x sweep values, a multiple of the device count) over the first N devices"""
    shard_envs: bool = False
    """(ppo/a2c) shard each program's environments over --devices instead, gradients averaged across devices"""
    coordinator: str | None = None
    """one run over several processes (one per host; jaxrl_cc.distributed): HOST:PORT of process 0's host and a
    free port, the same in every process; or 'auto' to read it, the process count and this process's id from
    the cluster's environment (SLURM, Open MPI); needs --devices all"""
    num_processes: int | None = None
    """with --coordinator HOST:PORT: how many processes take part in the run"""
    process_id: int | None = None
    """with --coordinator HOST:PORT: this process's id, 0..num_processes-1 (process 0 writes the run folder's files)"""
    time_budget_s: float | None = None
    """stop rule: wall-clock budget after compiling; stop before an evaluation period that would end past it"""
    stop_at_return: float | None = None
    """stop rule: stop after the first evaluation whose mean return over all programs is at least this"""
    stop_at_wall_s: float | None = None
    """stop rule: stop after the first evaluation at least this many seconds into the run's training clock,
    which --resume carries on: T seconds of training in all, over several processes"""
    run_dir: str | None = None
    """output folder (default runs/ALGO-PRESET-TIMESTAMP)"""
    resume: str | None = None
    """continue the run in this folder from its last checkpoint (optionally with a larger --total-env-steps)"""
    checkpoint: bool = True
    """save the whole training state with orbax (every --checkpoint-every evaluations and at the end)"""
    checkpoint_every: int = 5
    """evaluations between periodic checkpoints (one is always written at the end)"""
    keep_checkpoints: int = 2
    """how many of the newest checkpoints to keep (RUN_DIR/checkpoint/STEP, STEP = evaluation periods done)"""
    async_checkpoint: bool = False
    """write checkpoints in the background while training goes on (the host holds a copy of the state meanwhile)"""
    compile_cache: bool = True
    """keep compiled programs in the persistent XLA cache (~/.cache/jaxrl_cc/xla, or $JAXRL_CC_COMPILE_CACHE;
    jaxrl_cc.compile_cache), so that the same configuration's next run loads them instead of compiling"""
    quiet: bool = False
    """no progress bar or messages"""
    video: bool = False
    """at the end, render the first program's deterministic policy (RUN_DIR/videos: GIF/MP4 + filmstrip)"""

    def validate(self) -> RunSpec:
        """Raise a ValueError naming the field, its value and what is allowed; checks that need no configs."""
        if isinstance(self.num_seeds, bool) or not isinstance(self.num_seeds, int) or self.num_seeds < 1:
            raise ValueError(f"num_seeds must be a positive int, got {self.num_seeds!r}")
        if isinstance(self.checkpoint_every, bool) or not isinstance(self.checkpoint_every, int) \
                or self.checkpoint_every < 1:
            raise ValueError(f"checkpoint_every must be a positive int, got {self.checkpoint_every!r}")
        r = self.stop_at_return
        if r is not None and (isinstance(r, bool) or not isinstance(r, (int, float)) or not math.isfinite(r)):
            raise ValueError(f"stop_at_return must be a finite number (a mean eval return) or None, got {r!r}")
        check_seconds("stop_at_wall_s", self.stop_at_wall_s)
        check_seconds("time_budget_s", self.time_budget_s)
        if isinstance(self.keep_checkpoints, bool) or not isinstance(self.keep_checkpoints, int) \
                or self.keep_checkpoints < 1:
            raise ValueError(f"keep_checkpoints must be a positive int, got {self.keep_checkpoints!r}")
        if self.video and not self.checkpoint:
            raise ValueError("--video renders from the run's checkpoint; drop --no-checkpoint")
        from jaxrl_cc import distributed

        distributed.check(self.coordinator, self.num_processes, self.process_id)
        if self.video and self.coordinator is not None:
            raise ValueError("--video renders in one process; drop --coordinator, or render the finished run with "
                             "experiments/render.py RUN_DIR")
        return self

    @classmethod
    def from_dict(cls, values: dict[str, Any]) -> RunSpec:
        """The spec a config.json recorded (`"args"`); fields it lacks take their defaults, unknown ones are named."""
        names = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(values) - names)
        if unknown:
            raise ValueError(f"config.json args has fields {unknown} that RunSpec does not know")
        return cls(**{k: tuple(v) if isinstance(v, list) else v for k, v in values.items()})
