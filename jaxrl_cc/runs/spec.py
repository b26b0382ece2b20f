"""`RunSpec`: one validated, serializable description of a training run.

    spec = RunSpec(algo="sac", num_seeds=5, stop_at_return=4500)
    summary = jaxrl_cc.runs.runner.train(spec)

`experiments/run.py` parses exactly these fields (`tyro.cli(RunSpec)`); `config.json` records the
spec (`"args"`), and `--resume RUN_DIR` reads it back. What the spec resolves to (the algorithm
and train configs, the env and its options, the programs' labels) is `jaxrl_cc.runs.plan.Plan`.
"""

from __future__ import annotations

import dataclasses
import functools
import os
import typing
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Literal

import tyro

from jaxrl_cc.common import checks


@dataclass(frozen=True)
class RunSpec:
    """What to train, on what, how many, when to stop and what to write."""

    algo: str = "sac"
    """algorithm, a name of the jaxrl_cc.algos registry: sac, td3, ddpg, ppo, a2c, or one registered"""
    preset: Literal["default", "tiny", "cheap", "fast", "sample"] = "default"
    """default: Walker2d on one GPU; tiny: a CPU smoke run; cheap: PointMass learning check; fast: the
    large-batch FastTD3/FastSAC recipe (off-policy) on one GPU; sample: CrossQ (SAC) on one env, one update
    per transition"""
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
    """step the evaluation episodes as extra rows of the training chunks (jaxrl_cc.training.inloop_eval) instead of
    pausing training to evaluate after each one; a result arrives `eval_cohorts` chunks after its parameters,
    and the final parameters get one separate evaluation at the end"""
    set: tyro.conf.UseAppendAction[tuple[str, ...]] = field(default_factory=tuple)
    """algorithm hyperparameters, FIELD=VALUE, one per --set (repeat it), e.g. --set actor_lr=1e-3 --set layer_norm=true"""
    sweep: str | None = None
    """FIELD=V1,V2,... (or FIELD1+FIELD2=V1,...): train every value (x num_seeds) in the same vmapped program"""
    randomize: str | None = None
    """domain randomization: every training env draws its perturbation at every reset from a preset's ranges,
    mild or strong (jaxrl_cc.envs.randomize; evaluations stay nominal); none: no randomization"""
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
    """one run over several processes (one per host; jaxrl_cc.runs.distributed): HOST:PORT of process 0's host and a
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
    """output folder (default runs/ALGO-PRESET-TIMESTAMP); it must be new or empty, unless --overwrite"""
    overwrite: bool = False
    """replace the run in --run-dir (its config, metrics, summary, checkpoints, policy, videos); refused for a
    folder that holds anything else than a run's files"""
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
    jaxrl_cc.runs.compile_cache), so that the same configuration's next run loads them instead of compiling"""
    quiet: bool = False
    """no progress bar or messages"""
    video: bool = False
    """at the end, render the first program's deterministic policy (RUN_DIR/videos: GIF/MP4 + filmstrip)"""

    # the numeric fields and their kinds of value (jaxrl_cc.common.checks): each checked before anything compiles
    KINDS = {"num_seeds": "count", "seed": "index", "total_env_steps": "count", "num_envs": "count",
             "updates_per_step": "count", "batch_size": "count", "buffer_size": "count", "rollout_length": "count",
             "eval_every": "count", "naconmax": "count", "njmax": "count", "randomize_fields": "count",
             "num_processes": "count", "process_id": "index", "time_budget_s": "seconds",
             "stop_at_return": "finite", "stop_at_wall_s": "seconds", "checkpoint_every": "count",
             "keep_checkpoints": "count"}

    def validate(self) -> RunSpec:
        """Raise a ValueError naming the field, its value and what is allowed; checks that need no configs."""
        checks.check_fields(self, self.KINDS)
        if self.seed + self.num_seeds - 1 > checks.INT_MAX:
            raise ValueError(f"seed={self.seed} with num_seeds={self.num_seeds} is invalid; allowed: seeds up to "
                             f"{checks.INT_MAX} (seed + num_seeds - 1)")
        if self.resume is not None and self.overwrite:
            raise ValueError(f"--overwrite with --resume {self.resume!r} is invalid; allowed: one of them (--resume "
                             "continues the run, --overwrite replaces it with a new one)")
        if self.video and not self.checkpoint:
            raise ValueError("--video renders from the run's checkpoint; drop --no-checkpoint")
        from jaxrl_cc.runs import distributed

        distributed.check(self.coordinator, self.num_processes, self.process_id)
        if self.video and self.coordinator is not None:
            raise ValueError("--video renders in one process; drop --coordinator, or render the finished run with "
                             "experiments/render.py RUN_DIR")
        return self

    @staticmethod
    def given(argv: list[str]) -> frozenset[str]:
        """The fields a command line sets (`--num-seeds 5`, `--num_seeds=5`, `--no-checkpoint`), whatever their values."""
        names = {f.name for f in dataclasses.fields(RunSpec)}
        out = set()
        for token in argv:
            if token.startswith("--"):
                name = token[2:].split("=", 1)[0].replace("-", "_")
                name = name if name in names else name.removeprefix("no_")
                if name in names:
                    out.add(name)
        return frozenset(out)

    def resume_conflicts(self, saved_args: dict[str, Any], defining: tuple[str, ...],
                         explicit: frozenset[str] = frozenset()) -> list[str]:
        """The flags of this spec (set on its command line, `explicit`, or away from their defaults) that would
        change the run `saved_args` (config.json's `args`) describes: its `defining` fields, except a larger
        `total_env_steps`, which extends it. One "--flag VALUE (the run has SAVED)" per difference."""
        defaults = {f.name: (f.default if f.default is not dataclasses.MISSING else f.default_factory())
                    for f in dataclasses.fields(self)}
        out = []
        for name in defining:
            value = getattr(self, name)
            if name not in explicit and value == defaults[name]:
                continue
            was = saved_args.get(name, defaults[name])
            was = tuple(was) if isinstance(was, list) else was
            if name == "total_env_steps" and value is not None and (was is None or value >= was):
                continue
            if value != was:
                show = lambda v: (" ".join(v) or "none") if isinstance(v, tuple) else v  # noqa: E731
                out.append(f"--{name.replace('_', '-')} {show(value)} (the run has {show(was)})")
        if self.run_dir is not None and os.path.abspath(self.run_dir) != os.path.abspath(self.resume or ""):
            out.append(f"--run-dir {self.run_dir} (the run is in {self.resume})")
        return out

    @classmethod
    def from_dict(cls, values: dict[str, Any]) -> RunSpec:
        """The spec a config.json recorded (`"args"`); fields it lacks take their defaults, unknown ones are named."""
        names = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(values) - names)
        if unknown:
            raise ValueError(f"config.json args has fields {unknown} that RunSpec does not know")
        return cls(**{k: tuple(v) if isinstance(v, list) else v for k, v in values.items()})


# ------------------------------------------------------------------ --set and --sweep values
def parse_value(text: str) -> float:
    try:
        return float(text)
    except ValueError:
        raise ValueError(f"expected a number, got {text!r}") from None


def numeric_fields(config: Any) -> list[str]:
    """The fields of an algorithm config that are pytree leaves: numbers a sweep can vary."""
    return [f.name for f in dataclasses.fields(config) if f.metadata.get("pytree_node", True)]


def _parse_bool(text: str) -> bool:
    if text.lower() not in ("true", "false"):
        raise ValueError(f"expected true or false, got {text!r}")
    return text.lower() == "true"


def _parse_int(text: str) -> int:
    try:
        return int(text)
    except ValueError:
        raise ValueError(f"expected an int, got {text!r}") from None


def _parse_sizes(text: str, optional: bool = False) -> tuple[int, ...] | None:
    """Layer sizes "256,256"; "none" too where the field may be None."""
    if optional and text.lower() == "none":
        return None
    try:
        return tuple(int(v) for v in text.split(","))
    except ValueError:
        raise ValueError(f"expected sizes like 256,256{' or none' if optional else ''}, got {text!r}") from None


def _static_parser(kind: Any) -> Callable[[str], Any] | None:
    """How `--set` reads a static (structural) field of type `kind`: a bool, an int, or layer sizes
    (`tuple[int, ...]`, optionally `| None`); None for a type it cannot set."""
    if kind in (bool, int):
        return _parse_bool if kind is bool else _parse_int
    args = set(typing.get_args(kind))
    sizes = tuple[int, ...]
    if kind == sizes or args == {sizes, type(None)}:
        return functools.partial(_parse_sizes, optional=kind != sizes)
    return None


def settable_fields(config: Any) -> dict[str, Callable[[str], Any]]:
    """The fields `--set` can change, each with its parser: every numeric field, and the static ones
    that are bools, ints or layer sizes (each change of those is another compiled program)."""
    hints = typing.get_type_hints(type(config))
    out = {}
    for f in dataclasses.fields(config):
        parser = parse_value if f.metadata.get("pytree_node", True) else _static_parser(hints[f.name])
        if parser is not None:
            out[f.name] = parser
    return out


def apply_overrides(config: Any, assignments: list[str]) -> Any:
    """`FIELD=VALUE` strings applied to a config; unknown fields and unreadable values are rejected by name."""
    allowed = settable_fields(config)
    changes = {}
    for item in assignments:
        if "=" not in item:
            raise ValueError(f"--set expects FIELD=VALUE, got {item!r}")
        name, value = item.split("=", 1)
        if name not in allowed:
            raise ValueError(f"--set {name}: unknown hyperparameter for {type(config).__module__}; allowed: {', '.join(allowed)}")
        try:
            changes[name] = allowed[name](value)
        except ValueError as err:
            raise ValueError(f"--set {name}={value}: {err}") from None
    return config.replace(**changes)
