"""The run pipeline: `RunSpec` -> `Plan` (resolved and validated) -> `Programs` (compiled) -> the loop.

    summary = train(RunSpec(algo="sac", num_seeds=5))     # or run(algo="sac", num_seeds=5)

`resolve(spec)` turns the spec into configs, the env, the programs (seeds x sweep values) and their
placement, before anything compiles; `train` writes config.json, compiles the vmapped init /
warm-up / chunk / evaluation programs (`compile_programs`) and drives them with the outputs and
stop rules of `jaxrl_cc.outputs`. The device does all the work inside `run_chunk` (one `lax.scan`
of env steps and updates per evaluation period); the host only logs between chunks.
"""

from __future__ import annotations

import dataclasses
import functools
import os
import time
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from types import ModuleType
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from jaxrl_cc import _gc, algos, compile_cache, distributed, outputs, presets, randomize, runs, sharding
from jaxrl_cc import buffer as rb
from jaxrl_cc import checkpoint as ckpt
from jaxrl_cc.envs import make_env
from jaxrl_cc.outputs import budget_exhausted  # noqa: F401  (part of this module's API)
from jaxrl_cc.spec import RunSpec
from jaxrl_cc.train import example_transition, make_train, state_axes  # noqa: F401
from jaxrl_cc.train_onpolicy import make_train as make_train_onpolicy

# Every XLA compilation in this process, counted through jax.monitoring: the training loop
# reads it before and after each chunk to prove nothing recompiles between chunks.
_COMPILES = [0]
_COMPILE_EVENT = "/jax/core/compile/backend_compile_duration"


def _count_compile(event: str, duration: float, **kwargs: Any) -> None:
    if event == _COMPILE_EVENT:
        _COMPILES[0] += 1


jax.monitoring.register_event_duration_secs_listener(_count_compile)


class NonFiniteError(FloatingPointError):
    """A loss, metric or state became NaN/inf; the message names the step and the component."""


def parse_value(text: str) -> float:
    try:
        return float(text)
    except ValueError:
        raise ValueError(f"expected a number, got {text!r}") from None


def numeric_fields(config: Any) -> list[str]:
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


def _static_parser(annotation: Any) -> Any:
    """How `--set` reads a static (structural) field from its type: a bool, an int, or layer sizes;
    None for a type it cannot set."""
    kind = (annotation if isinstance(annotation, str) else getattr(annotation, "__name__", str(annotation)))
    kind = kind.replace(" ", "")
    if kind in ("bool", "int"):
        return _parse_bool if kind == "bool" else _parse_int
    if kind.startswith("tuple[int,...]"):
        return functools.partial(_parse_sizes, optional=kind.endswith("|None"))
    return None


def settable_fields(config: Any) -> dict[str, Any]:
    """The fields `--set` can change, each with its parser: every numeric field, and the static ones
    that are bools, ints or layer sizes (each change of those is another compiled program)."""
    out = {}
    for f in dataclasses.fields(config):
        parser = parse_value if f.metadata.get("pytree_node", True) else _static_parser(f.type)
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


def _health_problem(name: str) -> str:
    """What a `nonfinite_*` count of the chunk's health checks names (jaxrl_cc.loops)."""
    return {"nonfinite_obs": "observations", "nonfinite_reward": "rewards"}.get(name, name.removeprefix("nonfinite_"))


def check_finite(metrics: dict[str, np.ndarray], env_steps: int, labels: list[str], steps_per_iter: int = 0,
                 num_iters: int = 0) -> None:
    """Raise `NonFiniteError` naming the component, the env step and the programs where something is NaN/inf.

    First the health checks (`nonfinite_obs`, `nonfinite_reward`, `nonfinite_agent.FIELD`: the first
    iteration of the chunk that failed each, `jaxrl_cc.loops.chunk_metrics`): the earliest one is
    named, with the env step it happened at (from `steps_per_iter` and the chunk's `num_iters`), and
    the others it spread to. `nonfinite_env_steps` counts physics blow-ups the env's guard already
    ended, and is only reported. Then every metric; NaN is allowed where it means "nothing yet": no
    training episode ended in the period, or an in-loop evaluation has no result yet (`eval_valid` 0)."""
    checks = [n for n in metrics if n.startswith("nonfinite_") and n != "nonfinite_env_steps"]
    failed = [n for n in checks if (np.asarray(metrics[n]) > 0).any()]
    if failed:
        def first_iter(n):
            v = np.asarray(metrics[n]).reshape(-1)
            return int(v[v > 0].min())

        # the likely cause first: the earliest, then what the env returned, then parameters, then the rest
        failed.sort(key=lambda n: (first_iter(n), n not in ("nonfinite_obs", "nonfinite_reward"),
                                   not n.endswith("params"), n))
        first, it = failed[0], first_iter(failed[0])
        which = [labels[i] for i in np.flatnonzero(np.asarray(metrics[first]).reshape(-1) == it)]
        at = env_steps - (num_iters - it) * steps_per_iter if num_iters else env_steps
        also = f"; it spread to {', '.join(_health_problem(n) for n in failed[1:])}" if failed[1:] else ""
        raise NonFiniteError(f"non-finite {_health_problem(first)} at env step {at} in {', '.join(which)}{also}")
    pending = np.asarray(metrics.get("eval_valid", 1.0)) <= 0
    for name, value in metrics.items():
        if name in ("train_episode_return", "eval_return_std"):
            continue  # NaN means "no episode finished in this period"
        bad = ~np.isfinite(np.asarray(value, np.float64))
        if name in ("eval_return", "eval_length"):
            bad &= ~pending
        if bad.any():
            which = [labels[i] for i in np.flatnonzero(bad.reshape(-1))]
            raise NonFiniteError(f"non-finite {name} at env step {env_steps} in {', '.join(which)}")


def env_options(env_name: str, physics_precision: str, impl: str | None = None, naconmax: int | None = None,
                njmax: int | None = None) -> dict[str, Any]:
    """The env's constructor options a run records in config.json (`env_options`); checked here.

    `physics_precision` goes to the envs that take it (the MJX ones); PointMass has no physics. MuJoCo
    Warp's options (`impl="warp"` and its sizes) are recorded only for a Warp run; the env checks them.
    `impl` None is the task's default (`base.default_impl`); "jax" is recorded where that is another.
    """
    from jaxrl_cc.envs import base
    from jaxrl_cc.envs.walker2d import check_physics_precision

    check_physics_precision(physics_precision, owner="--physics-precision: Walker2d")
    out = {"physics_precision": physics_precision} if base.env_accepts(env_name, "physics_precision") else {}
    impl = base.default_impl(env_name) if impl is None else impl
    if impl != "jax" or naconmax is not None or njmax is not None:
        if not base.env_accepts(env_name, "impl"):
            raise ValueError(f"--impl {impl}: env {env_name!r} has no MJX physics; allowed: --impl jax")
        out.update(impl=impl, naconmax=naconmax, njmax=njmax)
    elif base.default_impl(env_name) != "jax":
        out["impl"] = "jax"
    return out


def schedule(tc: Any, steps_per_iter: int) -> dict[str, Any]:
    """The env-step schedule a train config resolves to, per seed, and whether it rounds what was asked.

    The loop runs whole iterations of `steps_per_iter` transitions (the envs' step, or an on-policy
    rollout): the warm-up is rounded up to whole iterations, the evaluation period down (at least
    one), and the run ends after the last whole period that fits in `total_env_steps`.
    """
    warmup = tc.warmup_iters * steps_per_iter
    period = tc.iters_per_eval * steps_per_iter
    total = warmup + tc.num_evals * period
    rounded = (total != tc.total_env_steps or period != tc.eval_every
               or warmup != getattr(tc, "learning_starts", 0))
    text = (f"{total:,} env steps per seed = " + (f"warm-up {warmup:,} + " if warmup else "")
            + f"{tc.num_evals} evaluation period(s) of {period:,} ({tc.iters_per_eval} x {steps_per_iter:,})")
    if rounded:
        asked = [f"total_env_steps={tc.total_env_steps:,}", f"eval_every={tc.eval_every:,}"]
        if warmup:
            asked.append(f"learning_starts={tc.learning_starts:,}")
        text += (f"; asked {', '.join(asked)}: the loop runs whole iterations of {steps_per_iter:,} transitions "
                 "and stops after the last whole evaluation period that fits")
    return {"warmup_env_steps": warmup, "eval_period_env_steps": period, "num_evals": tc.num_evals,
            "total_env_steps": total, "rounded": rounded, "text": text}



# ------------------------------------------------------------------ RunSpec -> Plan
@dataclass
class Plan:
    """What a `RunSpec` resolves to, validated, before anything compiles."""

    spec: RunSpec
    module: ModuleType  # the algorithm's implementation (jaxrl_cc.algos registry)
    on_policy: bool
    config: Any  # the algorithm's Config (the sweep's base)
    configs: Any  # `config`, or the sweep's configs stacked on a leading program axis
    cfg_axis: int | None
    tc: Any  # the train config (off- or on-policy)
    env_name: str
    env: Any
    labels: list[str]  # one per program: "seed=S" or "seed=S,FIELD=V"
    sweep_values: list[float | None]
    keys: jax.Array  # [programs, 2]
    placement: sharding.Placement
    schedule: dict[str, Any]
    run_dir: str
    resolved: dict[str, Any]  # config.json
    saved: dict[str, Any] | None  # the config.json of the run resumed
    randomization: Any = None  # the randomize.Sampler the training envs draw from (None: nominal training)

    @property
    def num_programs(self) -> int:
        return len(self.labels)

    @property
    def steps_per_iter(self) -> int:
        """Transitions per program in one iteration: an on-policy rollout, or one step of the envs."""
        return self.tc.steps_per_iter


def _resumed(spec: RunSpec) -> tuple[RunSpec, dict[str, Any], Any]:
    """`spec` continued from `spec.resume`: the saved run's defining fields (sizes, seeds, sweep, env),
    this call's stop rules and outputs; a larger `total_env_steps` extends it. Returns the saved config
    and its algorithm config too."""
    saved = runs.read_resume_config(spec.resume)
    args = {**saved["args"], "set": []}  # `set` is already part of the saved algo_config
    if spec.total_env_steps is not None:
        args["total_env_steps"] = spec.total_env_steps
    # a run saved before the option existed ran the backend's default precision
    args["physics_precision"] = runs.env_options(saved).get("physics_precision", "highest")
    args["impl"] = runs.env_options(saved).get("impl", "jax")  # recorded where not "jax"
    args.setdefault("env", saved["env"])
    defining = RunSpec.from_dict(args)
    keep = {f: getattr(defining, f) for f in DEFINING}
    algo_config = runs.from_dict(algos.get(defining.algo).module.Config, saved["algo_config"])
    return dataclasses.replace(spec, **keep, run_dir=spec.resume), saved, algo_config


# the fields of a RunSpec that define the run (recorded in config.json's "args"); the others (stop
# rules, outputs, placement) belong to the process that trains it
DEFINING = ("algo", "preset", "env", "physics_precision", "impl", "naconmax", "njmax", "num_seeds", "seed",
            "total_env_steps", "num_envs",
            "updates_per_step", "batch_size", "buffer_size", "eval_every", "eval_in_loop", "set", "sweep",
            "rollout_length", "randomize", "randomize_range", "randomize_fields")


def _configs(spec: RunSpec, algo_config: Any) -> tuple[ModuleType, bool, Any, Any]:
    """The algorithm module, on-policy flag, its Config (preset, overrides) and the train config, validated."""
    entry = algos.get(spec.algo)
    base = algo_config if algo_config is not None else presets.algo_config(spec.algo, spec.preset, spec.env)
    config = apply_overrides(base, list(spec.set))
    tc = presets.train_config(spec.algo, spec.preset)
    common = dict(total_env_steps=spec.total_env_steps, num_envs=spec.num_envs, eval_every=spec.eval_every)
    own = ("rollout_length",) if entry.on_policy else ("updates_per_step", "batch_size", "buffer_size")
    other = ("updates_per_step", "batch_size", "buffer_size") if entry.on_policy else ("rollout_length",)
    for k in other:
        if getattr(spec, k) is not None:
            raise ValueError(f"--{k.replace('_', '-')} does not apply to {spec.algo} "
                             f"({'on' if entry.on_policy else 'off'}-policy); allowed: {', '.join(sorted(own))}")
    specific = {k: getattr(spec, k) for k in own}
    tc = tc.replace(**{k: v for k, v in {**common, **specific}.items() if v is not None}, eval_in_loop=spec.eval_in_loop)
    tc.validate()
    config.validate()
    if spec.shard_envs and not entry.on_policy:
        raise ValueError(f"--shard-envs applies to the on-policy algorithms ({', '.join(presets.ON_POLICY)}), "
                         f"not {spec.algo}; off-policy runs shard seeds with --devices alone")
    if spec.shard_envs and distributed.is_multi_process():
        raise ValueError(f"--shard-envs is not supported across {jax.process_count()} processes; allowed: "
                         "sharding the programs (seeds x sweep values), --shard-envs off")
    return entry.module, entry.on_policy, config, tc


def _programs(spec: RunSpec, config: Any) -> tuple[list[str], str | None, list, Any, int | None, jax.Array]:
    """Sweep values x seeds: labels, the sweep field and values, the stacked configs, their axis, the keys.

    `FIELD=V1,V2,...`; `FIELD1+FIELD2=V1,...` sets every named field to each value (tied, e.g. all
    learning rates)."""
    sweep_field, sweep_values, tied = None, [None], []
    if spec.sweep:
        if "=" not in spec.sweep:
            raise ValueError(f"--sweep expects FIELD=V1,V2,... or FIELD1+FIELD2=V1,V2,..., got {spec.sweep!r}")
        sweep_field, values = spec.sweep.split("=", 1)
        tied = sweep_field.split("+")
        for name in tied:
            if name not in numeric_fields(config):
                raise ValueError(f"--sweep {name}: not a numeric hyperparameter; allowed: {', '.join(numeric_fields(config))}")
        sweep_values = [parse_value(v) for v in values.split(",") if v]
    seeds = range(spec.num_seeds)
    labels = [f"seed={spec.seed + s}" + (f",{sweep_field}={v:g}" if sweep_field else "") for v in sweep_values for s in seeds]
    keys = jnp.stack([jax.random.PRNGKey(spec.seed + s) for _ in sweep_values for s in seeds])
    if not sweep_field:
        return labels, None, sweep_values, config, None, keys
    configs = jax.tree.map(lambda *xs: jnp.stack([jnp.asarray(x, jnp.float32) for x in xs]),
                           *[config.replace(**dict.fromkeys(tied, v)) for v in sweep_values for _ in seeds])
    return labels, sweep_field, sweep_values, configs, 0, keys


def randomization_of(spec: RunSpec, saved: dict[str, Any] | None) -> randomize.Randomization | None:
    """The run's domain randomization: the resumed run's own (config.json `randomization`), else the spec's."""
    if saved is not None and saved.get("randomization"):
        return randomize.Randomization.from_dict(saved["randomization"])
    return randomize.resolve(spec.randomize, spec.randomize_range, spec.randomize_fields)


def resolve(spec: RunSpec, algo_config: Any = None) -> Plan:
    """Validate `spec` and resolve it into a `Plan`; nothing is compiled, config.json is not written yet.

    With `spec.resume` the saved run's defining fields and algorithm config replace the spec's
    (`_resumed`); `algo_config`, if given, replaces the preset's algorithm config.
    """
    saved = None
    if spec.resume is not None:
        spec, saved, algo_config = _resumed(spec)
    spec.validate()
    module, on_policy, config, tc = _configs(spec, algo_config)
    env_name = spec.env or presets.preset_env(spec.preset)
    env_opts = env_options(env_name, spec.physics_precision, spec.impl, spec.naconmax, spec.njmax)
    env = make_env(env_name, **env_opts)
    randomization = randomization_of(spec, saved)
    labels, sweep_field, sweep_values, configs, cfg_axis, keys = _programs(spec, config)
    n = len(labels)
    device_list = sharding.resolve_devices(spec.devices)
    if spec.shard_envs:
        placement = sharding.Placement.envs(device_list, tc.num_envs)
    else:
        placement = sharding.Placement.programs(
            device_list, n, f"num_seeds={spec.num_seeds} x {len(sweep_values)} sweep value(s)")
    if env_opts.get("impl") == "warp" and placement.num_devices > 1:  # Warp's shared contact buffers: no program axis
        raise ValueError(f"--impl warp runs on one device, got --devices {spec.devices!r}; allowed: --devices 1")
    if not on_policy:  # copies per device: the program axis is split, unless the "devices" share host RAM
        per_device = n // jax.process_count() if jax.default_backend() == "cpu" else n // placement.num_devices
        rb.check_capacity(tc.buffer_size, example_transition(env.observation_size, env.action_size), copies=per_device)
    keys = placement.put(keys, placement.batch)
    if cfg_axis == 0:
        configs = placement.put(configs, placement.batch)
    sched = schedule(tc, tc.steps_per_iter)
    run_dir = spec.run_dir or os.path.join("runs", f"{spec.algo}-{spec.preset}-{time.strftime('%Y%m%d-%H%M%S')}")
    args = {k: (list(v) if isinstance(v := getattr(spec, k), tuple) else v) for k in DEFINING}
    resolved = {"args": args, "algo": spec.algo, "preset": spec.preset, "env": env_name, "env_options": env_opts,
                "labels": labels, "sweep_field": sweep_field, "sweep_values": sweep_values,
                "randomization": None if randomization is None else randomization.to_dict(),
                "algo_config": runs.config_dict(config), "train_config": runs.config_dict(tc), "schedule": sched,
                "device": str(jax.devices()[0].device_kind), "packages": ckpt.package_versions(),
                "placement": {"devices": [str(d) for d in device_list], "sharded_axis": placement.axis,
                              "num_processes": jax.process_count()}}
    if saved is not None:
        runs.check_same_run(saved, resolved)
    return Plan(spec, module, on_policy, config, configs, cfg_axis, tc, env_name, env, labels, sweep_values, keys,
                placement, sched, run_dir, resolved, saved,
                None if randomization is None else randomization.sampler(env))


# ------------------------------------------------------------------ Plan -> Programs
@dataclass
class Programs:
    """The compiled, vmapped programs of a plan (and the host-side trace counts)."""

    init: Callable
    warmup: Callable
    chunk: Any  # compiled: (ts, configs, eval keys [programs, 2]) -> (ts, metrics)
    evaluate: Any  # compiled: (ts, keys [programs, 2], configs) -> EvalResult
    state_sharding: Any
    traces: dict[str, int]


def _jitted(plan: Plan) -> tuple[Callable, Callable, Callable, Callable, Any, dict[str, int]]:
    """init `(keys, configs)`, warm-up `(ts, configs)`, chunk `(ts, configs, eval_keys)` and evaluation
    `(ts, eval_keys, configs)`, vmapped over the programs and jitted with the plan's placement; the
    chunk's `eval_keys` [programs, 2] begin its cohort of in-loop evaluation episodes (unused without)."""
    tc, cfg_axis, placement = plan.tc, plan.cfg_axis, plan.placement
    tr = (make_train_onpolicy if plan.on_policy else make_train)(plan.module, plan.env, plan.randomization)
    key = jax.ShapeDtypeStruct(plan.keys.shape[1:], plan.keys.dtype)  # one program's (shape only: no shard read)
    ts_axes = state_axes(jax.eval_shape(lambda k, c: tr.init(k, c, tc), key, plan.config))
    ts_sh, batch_sh, jit = placement.state(ts_axes), placement.batch, placement.jit
    traces = {"chunk": 0, "eval": 0}  # Python side effects run once per trace

    def chunk_body(ts, c, k):
        traces["chunk"] += 1
        return tr.run_chunk(ts, c, tc, tc.iters_per_eval, k if tc.eval_in_loop else None)

    def eval_body(ts, k, c):
        traces["eval"] += 1
        return tr.evaluate(ts, k, c, tc)

    # vmap over programs; the shared update counter stays unbatched (see state_axes)
    chunk = jax.vmap(chunk_body, in_axes=(ts_axes, cfg_axis, 0), out_axes=(ts_axes, 0))
    init = jit(jax.vmap(lambda k, c: tr.init(k, c, tc), in_axes=(0, cfg_axis), out_axes=ts_axes), ts_sh)
    warm = jit(jax.vmap(lambda ts, c: tr.warmup(ts, c, tc), in_axes=(ts_axes, cfg_axis), out_axes=ts_axes),
               ts_sh, donate_argnums=0)
    return (init, warm, jit(chunk, (ts_sh, batch_sh), donate_argnums=0),
            jit(jax.vmap(eval_body, in_axes=(ts_axes, 0, cfg_axis)), batch_sh), ts_sh, traces)


def compile_programs(plan: Plan) -> tuple[Programs, Any, list]:
    """The programs of `plan`, its initial state, and the chunk and evaluation compiling.

    The chunk and evaluation programs are traced here; on an accelerator they compile in two threads
    (XLA compiles outside the GIL) while the caller runs the warm-up; on the CPU the host's cores
    also run the programs, and overlapping only slows everything (measured on 2 cores), so they are
    compiled before returning. `finish_compiling` fills them in.
    """
    init, warm, chunk_fn, eval_fn, ts_sh, traces = _jitted(plan)
    if plan.saved is not None:  # a checkpoint of another state fails here, naming the leaf, before any compile
        target = {"ts": jax.eval_shape(init, plan.keys, plan.configs), "eval_key": jax.ShapeDtypeStruct((2,), jnp.uint32)}
        ckpt.check(runs.path(plan.run_dir, runs.CHECKPOINT), target)
    ts = init(plan.keys, plan.configs)
    lowered = (chunk_fn.lower(ts, plan.configs, plan.keys), eval_fn.lower(ts, plan.keys, plan.configs))
    on_cpu = jax.default_backend() == "cpu"
    pool = ThreadPoolExecutor(max_workers=1 if on_cpu else 2)
    pending = [pool.submit(low.compile) for low in lowered]
    pool.shutdown(wait=on_cpu)
    return Programs(init, warm, None, None, ts_sh, traces), ts, pending


def finish_compiling(programs: Programs, pending: list) -> Programs:
    programs.chunk, programs.evaluate = (f.result() for f in pending)
    return programs


# ------------------------------------------------------------------ the loop
@dataclass
class Progress:
    """Where a run stands: evaluation periods done, metrics rows, the curve, the training clocks."""

    start: int = 0  # periods done by earlier processes (resume)
    rows: list = dataclasses.field(default_factory=list)
    curve: list = dataclasses.field(default_factory=list)  # [(env_steps of the parameters, eval_return [programs])]
    curve_wall_s: list = dataclasses.field(default_factory=list)  # the training clock when each point was known
    train_s: float = 0.0
    wall0: float = 0.0  # training clock carried over from earlier processes (resume)
    passes: int = 0  # periods done, this process's included


def _restore(plan: Plan, ts: Any, programs: Programs) -> tuple[Any, jax.Array, Progress]:
    """The state, evaluation key and progress of the checkpoint of the run resumed."""
    ckpt_dir = runs.path(plan.run_dir, runs.CHECKPOINT)
    meta = ckpt.load_meta(ckpt_dir)  # the newest complete step
    ts, eval_key = ckpt.restore_train_state(ckpt_dir, ts, meta.get("step"))  # `ts`: the initial state, the target
    ts, eval_key = plan.placement.put(jax.tree.map(jnp.asarray, ts), programs.state_sharding), jnp.asarray(eval_key)
    n, start = plan.num_programs, meta["chunks_done"]
    # an earlier process's final evaluation is not final any more: this one writes its own
    rows = [r for r in runs.read_metrics(plan.run_dir) if r.get("phase", runs.TRAIN) == runs.TRAIN][: start * n]
    prog = Progress(start, rows, train_s=meta["train_s"], wall0=meta["wall_s"], passes=start)
    for c in range(start):
        _add_curve_point(prog, rows[c * n:(c + 1) * n])
    return ts, eval_key, prog


def _add_curve_point(prog: Progress, rows: list[dict[str, Any]]) -> None:
    """The curve's point of one period's rows (one per program), once its evaluation has a result: at
    the env steps of the parameters it scored, with the training clock of the period that reported it."""
    if (steps := runs.curve_point(rows[0])) is not None:
        prog.curve.append((steps, np.array([r["eval_return"] for r in rows])))
        prog.curve_wall_s.append(rows[0]["wall_s"])


def _eval_stats(result: Any, env_steps: int) -> dict[str, np.ndarray]:
    """A separate evaluation's statistics per program, as the in-loop evaluation reports them."""
    n = result.returns.shape[0]
    return {"eval_return": result.returns.mean(axis=-1), "eval_return_std": result.returns.std(axis=-1),
            "eval_length": result.lengths.mean(axis=-1), "eval_env_steps": np.full(n, env_steps),
            "eval_valid": np.ones(n, np.float32)}


def _eval_keys(plan: Plan, eval_key: jax.Array) -> tuple[jax.Array, jax.Array]:
    """The next evaluation key and this period's per-program keys [programs, 2], placed."""
    eval_key, k = jax.random.split(eval_key)
    return eval_key, plan.placement.put(jax.random.split(k, plan.num_programs), plan.placement.batch)


def _pass(plan: Plan, programs: Programs, ts: Any, eval_key: jax.Array, configs: Any, prog: Progress
          ) -> tuple[Any, jax.Array, dict[str, np.ndarray], int, float]:
    """One evaluation period: the training chunk (with its in-loop evaluation rows, `tc.eval_in_loop`),
    else the chunk then the separate evaluation; metrics checked for NaN/inf."""
    eval_key, keys = _eval_keys(plan, eval_key)
    t1 = time.perf_counter()
    ts, metrics = programs.chunk(ts, configs, keys)
    metrics = distributed.fetch(metrics)
    dt = time.perf_counter() - t1
    prog.train_s += dt
    env_steps = int(np.asarray(distributed.fetch(ts.env_steps))[0])
    if plan.tc.eval_in_loop:
        metrics["eval_env_steps"] = metrics.pop("eval_params_env_steps")
    else:
        metrics.update(_eval_stats(distributed.fetch(programs.evaluate(ts, keys, configs)), env_steps))
    check_finite(metrics, env_steps, plan.labels, plan.steps_per_iter, plan.tc.iters_per_eval)
    return ts, eval_key, metrics, env_steps, dt


def _rows(plan: Plan, prog: Progress, metrics: dict[str, np.ndarray], env_steps: int, wall_s: float,
          phase: str) -> list[dict[str, Any]]:
    spec = plan.spec
    return [{"program": label, "seed": spec.seed + j % spec.num_seeds, "phase": phase,
             "sweep_value": plan.sweep_values[j // spec.num_seeds], "env_steps": env_steps,
             "wall_s": wall_s, "train_s": round(prog.train_s, 3),
             **{k: float(np.asarray(v)[j]) for k, v in metrics.items()}} for j, label in enumerate(plan.labels)]


def _record(plan: Plan, prog: Progress, metrics: dict[str, np.ndarray], env_steps: int, wall_s: float,
            phase: str = runs.TRAIN) -> None:
    """Append this period's rows (one per program) and, once its evaluation has a result, its point of
    the curve (at the env steps of the parameters it scored)."""
    rows = _rows(plan, prog, metrics, env_steps, wall_s, phase)
    prog.rows.extend(rows)
    _add_curve_point(prog, rows)


def final_evaluation(plan: Plan, programs: Programs, ts: Any, eval_key: jax.Array, prog: Progress,
                     wall_s: float) -> float:
    """With in-loop evaluation, the run's last parameters scored by one separate evaluation: the rows of
    phase `final` and the curve's last point. Its key is folded from `eval_key`, which it leaves as it
    is, so that a run resumed from the last checkpoint evaluates as the same run trained straight on.
    Returns the seconds it took."""
    t0 = time.perf_counter()
    keys = plan.placement.put(jax.random.split(jax.random.fold_in(eval_key, 1), plan.num_programs),
                              plan.placement.batch)
    env_steps = int(np.asarray(distributed.fetch(ts.env_steps))[0])
    metrics = _eval_stats(distributed.fetch(programs.evaluate(ts, keys, plan.configs)), env_steps)
    check_finite(metrics, env_steps, plan.labels)
    _record(plan, prog, metrics, env_steps, wall_s, runs.FINAL)
    if distributed.is_primary():
        runs.write_metrics(plan.run_dir, prog.rows)
    return time.perf_counter() - t0


def stop_rules(spec: RunSpec) -> list[outputs.StopRule]:
    """The spec's stop rules, in the order they are checked: return, training clock, time budget."""
    rules = []
    if spec.stop_at_return is not None:
        rules.append(outputs.stop_at_return(spec.stop_at_return))
    if spec.stop_at_wall_s is not None:
        rules.append(outputs.stop_at_wall(spec.stop_at_wall_s))
    if spec.time_budget_s is not None:
        rules.append(outputs.time_budget(spec.time_budget_s))
    return rules


def loop(plan: Plan, programs: Programs, ts: Any, eval_key: jax.Array, prog: Progress, outs: list,
         rules: list[outputs.StopRule], console: Any, t_start: float) -> tuple[Any, jax.Array, str, list[int]]:
    """Evaluation periods until the schedule ends or a stop rule fires: `(ts, eval_key, stopped_by, compiles)`.

    `t_start` is the `perf_counter` time at which the run's training clock reads 0 (earlier
    processes' training counted in). `compiles` counts XLA compilations during each pass (the first
    may compile host-side ops; any later one means something retraced). A stop rule sees each
    period's evaluation (NaN while an in-loop evaluation has no result yet)."""
    configs, stopped_by, compiles = plan.configs, "total_env_steps", []
    for i in range(prog.start, plan.tc.num_evals):
        compiles0, t1 = _COMPILES[0], time.perf_counter()
        ts, eval_key, metrics, env_steps, dt = _pass(plan, programs, ts, eval_key, configs, prog)
        wall_s = round(time.perf_counter() - t_start, 3)  # the run's training clock at this evaluation
        _record(plan, prog, metrics, env_steps, wall_s)
        prog.passes = i + 1
        if np.sum(metrics.get("nonfinite_env_steps", 0)) > 0:
            console.print(f"[yellow]{int(np.sum(metrics['nonfinite_env_steps']))} env step(s) hit a non-finite physics "
                          f"state before env step {env_steps}: those episodes ended (terminated, zero reward; "
                          "metrics.csv: nonfinite_env_steps)[/yellow]")
        now = time.perf_counter()
        ev = outputs.Evaluation(i, env_steps, prog.rows, float(np.mean(metrics["eval_return"])), wall_s,
                                session_s=now - t_start - prog.wall0, pass_s=now - t1,
                                env_steps_per_s=plan.schedule["eval_period_env_steps"] * plan.num_programs / dt,
                                state=(ts, eval_key, prog.train_s, now - t_start),
                                eval_env_steps=int(np.asarray(metrics["eval_env_steps"])[0]))
        for out in outs:
            out.on_eval(ev)
        compiles.append(_COMPILES[0] - compiles0)
        messages = [rule.check(ev) for rule in rules]
        # process 0's choice in every process: the clock rules read each process's own clock
        fired = distributed.from_primary(next((j for j, msg in enumerate(messages) if msg is not None), -1))
        if fired >= 0:
            stopped_by = rules[fired].reason
            console.print(messages[fired])
            break
    return ts, eval_key, stopped_by, compiles


def _summary(plan: Plan, programs: Programs, prog: Progress, ts: Any, compile_s: float, wall_s: float,
             stopped_by: str, compiles: list[int]) -> dict[str, Any]:
    spec, tc, n = plan.spec, plan.tc, plan.num_programs
    final = prog.curve[-1][1]
    iters = prog.passes * tc.iters_per_eval
    updates_per_iter = plan.config.num_epochs * plan.config.num_minibatches if plan.on_policy else tc.updates_per_step
    return {
        "algo": spec.algo, "preset": spec.preset, "env": plan.env_name, "device": plan.resolved["device"],
        "programs": plan.labels,
        "final_eval_return": [float(x) for x in final], "final_eval_return_mean": float(np.mean(final)),
        "env_steps_per_program": int(prog.curve[-1][0]), "compile_and_warmup_s": round(compile_s, 2),
        "train_s": round(prog.train_s, 2), "wall_s_after_compile": round(wall_s, 2),
        "eval_in_loop": tc.eval_in_loop, "evaluation_periods": prog.passes,
        "curve_env_steps": [int(c[0]) for c in prog.curve],
        "curve_eval_return": [[float(x) for x in c[1]] for c in prog.curve],
        "curve_wall_s": list(prog.curve_wall_s),
        "env_steps_per_s_total": iters * plan.steps_per_iter * n / prog.train_s,
        "updates_per_s_per_program": iters * updates_per_iter / prog.train_s,
        "run_dir": plan.run_dir,
        "num_devices": plan.placement.num_devices, "sharded_axis": plan.placement.axis,
        "num_processes": jax.process_count(),
        "state_devices": sharding.devices_of(ts),
        "traces": dict(programs.traces),
        "compiles_per_loop_pass": compiles,
        "stopped_by": stopped_by, "stop_at_return": spec.stop_at_return,
        "stop_at_wall_s": spec.stop_at_wall_s, "time_budget_s": spec.time_budget_s,
    }


def _start(plan: Plan, console: Any) -> tuple[Programs, Any, jax.Array, Progress, float]:
    """Compiled programs, the initial (or restored) state, its evaluation key and progress, and the
    seconds spent compiling and warming up."""
    t0 = time.perf_counter()
    programs, ts, pending = compile_programs(plan)
    if plan.saved is not None:
        ts, eval_key, prog = _restore(plan, ts, programs)
        console.print(f"resumed {plan.run_dir} after {prog.start} evaluation(s), "
                      f"{int(prog.rows[-1]['env_steps']) if prog.rows else 0} env steps")
    else:
        ts = programs.warmup(ts, plan.configs)
        eval_key, prog = jax.random.PRNGKey(10_000 + plan.spec.seed), Progress()
    finish_compiling(programs, pending)
    jax.block_until_ready(ts)
    return programs, ts, eval_key, prog, time.perf_counter() - t0


def _announce(plan: Plan, console: Any) -> None:
    if jax.default_backend() == "cpu":
        console.print("[yellow]No GPU found: running on the CPU. MJX is slow here; the ETA below is measured, "
                      "not guessed (use --preset tiny for a smoke run).[/yellow]")
    placed = f" | {plan.placement.describe()}" if plan.placement.mesh is not None else ""
    rz = plan.resolved.get("randomization")
    placed += f" | randomized: {rz['preset'] or ', '.join(rz['ranges'])}" if rz else ""
    console.print(f"{plan.spec.algo} | preset={plan.spec.preset} | env={plan.env_name} | {plan.num_programs} program(s): "
                  f"{', '.join(plan.labels)} | device: {plan.resolved['device']}{placed}")
    if plan.schedule["rounded"]:
        console.print(f"schedule: {plan.schedule['text']}")


def _cache_note(cache: compile_cache.CacheStats) -> str:
    if cache.dir is None:
        return " (no compilation cache)"
    return f" ({cache.hits} of {cache.hits + cache.misses} programs from the compilation cache in {cache.dir})"


def train(spec: RunSpec, algo_config: Any = None, on_compiled: Callable[[], None] | None = None) -> dict:
    """Train the programs of `spec`; returns the summary also written to summary.json.

    `algo_config` replaces the preset's algorithm config. `on_compiled()`, if given, is called once
    after compiling and warming up, before the training clock (and `time_budget_s`) starts: e.g. to
    wait for its turn, so that processes sharing one device train one at a time
    (`experiments/ablation_td3.py`). See `RunSpec` for the fields, `jaxrl_cc.runs` for what is written.
    """
    from rich.console import Console

    distributed.initialize(spec.coordinator, spec.num_processes, spec.process_id)  # several processes: join them
    plan = resolve(spec, algo_config)
    spec, console = plan.spec, Console(quiet=plan.spec.quiet or not distributed.is_primary())  # one prints
    _announce(plan, console)
    if distributed.is_primary():
        runs.write_config(plan.run_dir, plan.resolved)
    cache = compile_cache.CacheStats(compile_cache.enable(spec.compile_cache)).listen()
    try:
        with _gc.fewer_collections():  # tracing allocates millions of short-lived objects (_gc)
            programs, ts, eval_key, prog, compile_s = _start(plan, console)
    finally:
        cache.stop()
    console.print(f"compiled and warmed up in {compile_s:.1f} s{_cache_note(cache)}")
    if on_compiled is not None:
        on_compiled()
    checkpoints = (ckpt.Checkpoints(runs.path(plan.run_dir, runs.CHECKPOINT), keep=spec.keep_checkpoints,
                                    async_save=spec.async_checkpoint) if spec.checkpoint else None)
    try:
        return _train(plan, programs, ts, eval_key, prog, console, checkpoints, compile_s, cache)
    finally:
        if checkpoints is not None:
            checkpoints.close()  # an async save still running completes first


def _train(plan: Plan, programs: Programs, ts: Any, eval_key: jax.Array, prog: Progress, console: Any,
           checkpoints: ckpt.Checkpoints | None, compile_s: float, cache: compile_cache.CacheStats) -> dict:
    """The loop, the final evaluation (in-loop runs), the last checkpoint and summary.json."""
    spec = plan.spec

    def save(state: tuple, chunks_done: int) -> None:  # metrics.csv is already current (written after each pass)
        ts, eval_key, train_s, wall_s = state
        checkpoints.save(chunks_done, {"ts": ts, "eval_key": eval_key},
                         meta={"config": plan.resolved, "chunks_done": chunks_done, "train_s": train_s, "wall_s": wall_s})

    outs = _outputs(plan, prog, console, save)
    t_start = time.perf_counter() - prog.wall0
    t_start_unix = time.time() - prog.wall0  # the training clock's zero on the wall (process-start timings)
    try:
        ts, eval_key, stopped_by, compiles = loop(plan, programs, ts, eval_key, prog, outs, stop_rules(spec), console,
                                                  t_start)
    finally:
        for out in outs:
            out.close()
    wall_s = time.perf_counter() - t_start
    final_s = final_evaluation(plan, programs, ts, eval_key, prog, round(wall_s, 3)) if plan.tc.eval_in_loop else 0.0
    if distributed.is_primary():
        runs.plot_curve(plan.run_dir, prog.curve, plan.labels, f"{spec.algo} on {plan.env_name}")
    summary = _summary(plan, programs, prog, ts, compile_s, wall_s, stopped_by, compiles)
    summary["compile_cache"] = cache.record()
    summary["train_clock_start_unix"] = round(t_start_unix, 3)
    summary["final_evaluation_s"] = round(final_s, 3)  # the in-loop run's separate evaluation of its last parameters
    if any(compiles[1:]):
        console.print(f"[yellow]warning: XLA compiled during later training chunks {compiles}: "
                      "something in the loop retraces[/yellow]")
    periodic = next((o for o in outs if isinstance(o, outputs.PeriodicCheckpoint)), None)
    if periodic is not None and prog.passes > periodic.last_saved:
        save((ts, eval_key, prog.train_s, wall_s), prog.passes)
    if distributed.is_primary():
        runs.write_summary(plan.run_dir, summary)
    final = prog.curve[-1][1]
    console.print(f"final eval return {summary['final_eval_return_mean']:.1f} (per program: "
                  f"{', '.join(f'{x:.0f}' for x in final)}) after {summary['env_steps_per_program']} steps; "
                  f"{summary['env_steps_per_s_total']:,.0f} env steps/s; outputs in {plan.run_dir}")
    return summary


def _outputs(plan: Plan, prog: Progress, console: Any, save: Callable) -> list:
    """metrics.csv, TensorBoard (if installed), the progress bar (those on process 0 only), periodic
    checkpoints (if on; every process writes its own shards)."""
    spec = plan.spec
    done = int(prog.rows[-1]["env_steps"]) if prog.rows else plan.schedule["warmup_env_steps"]
    outs: list = []
    if distributed.is_primary():
        outs.append(outputs.MetricsCsv(plan.run_dir))
        if outputs.TensorBoard.available():
            outs.append(outputs.TensorBoard(plan.run_dir, plan.num_programs))
        outs.append(outputs.Progress(console, spec.algo, plan.schedule["total_env_steps"], done, disable=spec.quiet))
    if spec.checkpoint:
        outs.append(outputs.PeriodicCheckpoint(save, spec.checkpoint_every, plan.tc.num_evals, prog.start))
    return outs


def run(algo_config: Any = None, on_compiled: Callable[[], None] | None = None, **fields: Any) -> dict:
    """`train(RunSpec(**fields), algo_config, on_compiled)`: the keyword form (lists become tuples)."""
    fields = {k: tuple(v) if isinstance(v, list) else v for k, v in fields.items()}
    if fields.get("set") is None:
        fields.pop("set", None)
    return train(RunSpec(**fields), algo_config=algo_config, on_compiled=on_compiled)
