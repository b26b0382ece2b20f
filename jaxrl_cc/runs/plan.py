"""RunSpec -> Plan: a spec validated and resolved into configs, the env, the programs and their placement.

    plan = resolve(RunSpec(algo="sac", num_seeds=5))   # nothing compiled, nothing written

`resolve` checks every value before anything compiles: the spec's kinds, the algorithm and train
configs (each swept one too), the env options, the devices, the replay memory, the run folder (a new
run's must be new or empty, `ownership.claim`) and, with `--resume`, that the flags agree with the run.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from types import ModuleType
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from jaxrl_cc import algos
from jaxrl_cc.envs import randomize
from jaxrl_cc.runs import distributed, folder as runs, ownership, sharding
from jaxrl_cc.training import presets
from jaxrl_cc.algos import buffer as rb
from jaxrl_cc.runs import checkpoint as ckpt
from jaxrl_cc.envs import env_options, make_env
from jaxrl_cc.runs.spec import RunSpec
from jaxrl_cc.training.train import example_transition
from jaxrl_cc.runs.spec import apply_overrides, parse_value, numeric_fields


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
    def restores(self) -> bool:
        """The run resumed has a checkpoint to continue from (without one it starts from the beginning)."""
        return self.saved is not None and runs.has_checkpoint(self.run_dir)

    @property
    def steps_per_iter(self) -> int:
        """Transitions per program in one iteration: an on-policy rollout, or one step of the envs."""
        return self.tc.steps_per_iter


def _resumed(spec: RunSpec, explicit: frozenset[str] = frozenset()) -> tuple[RunSpec, dict[str, Any], Any]:
    """`spec` continued from `spec.resume`: the saved run's defining fields (sizes, seeds, sweep, env),
    this call's stop rules and outputs; a larger `total_env_steps` extends it. A flag that would change
    the run (`explicit`: those its command line sets) is refused, each difference named. Returns the
    saved config and its algorithm config too."""
    saved = runs.read_resume_config(spec.resume)
    options = runs.saved_env_options(saved)
    # a run saved before the option existed ran the backend's default precision; "jax" where none is recorded
    was = {**saved["args"], "physics_precision": options.get("physics_precision", "highest"),
           "env": saved["args"].get("env") or saved["env"], "total_env_steps": saved["train_config"]["total_env_steps"],
           "impl": options.get("impl", "jax")}
    conflicts = spec.resume_conflicts(was, DEFINING, explicit)
    if conflicts:
        raise ValueError(f"--resume {spec.resume}: {'; '.join(conflicts)}: these would change the run; allowed: "
                         "a larger --total-env-steps, the stop rules and the output options")
    args = {**saved["args"], "set": []}  # `set` is already part of the saved algo_config
    if spec.total_env_steps is not None:
        args["total_env_steps"] = spec.total_env_steps
    args["physics_precision"], args["impl"] = was["physics_precision"], was["impl"]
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
        raise ValueError(f"--shard-envs applies to the on-policy algorithms ({', '.join(algos.names(on_policy=True))}), "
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
        if not sweep_values:
            raise ValueError(f"--sweep {spec.sweep!r} has no values; allowed: FIELD=V1,V2,...")
        for v in sweep_values:  # each swept config checked as --set checks one, before anything compiles
            try:
                config.replace(**dict.fromkeys(tied, v)).validate()
            except ValueError as err:
                raise ValueError(f"--sweep {sweep_field}={v:g}: {err}") from None
    seeds = range(spec.num_seeds)
    labels = [f"seed={spec.seed + s}" + (f",{sweep_field}={v:g}" if sweep_field else "") for v in sweep_values for s in seeds]
    seed_ids = np.tile(np.arange(spec.seed, spec.seed + spec.num_seeds, dtype=np.int64), len(sweep_values))
    keys = jax.vmap(jax.random.PRNGKey)(jnp.asarray(seed_ids, jnp.uint32))  # one call, however many seeds
    if not sweep_field:
        return labels, None, sweep_values, config, None, keys
    per_value = [config.replace(**dict.fromkeys(tied, v)) for v in sweep_values]  # value-major, as the labels
    configs = jax.tree.map(lambda *xs: jnp.repeat(jnp.stack([jnp.asarray(x, jnp.float32) for x in xs]),
                                                  spec.num_seeds, axis=0), *per_value)
    return labels, sweep_field, sweep_values, configs, 0, keys


def resolve(spec: RunSpec, algo_config: Any = None, explicit: frozenset[str] = frozenset()) -> Plan:
    """Validate `spec` and resolve it into a `Plan`; nothing is compiled, config.json is not written yet.

    With `spec.resume` the saved run's defining fields and algorithm config replace the spec's
    (`_resumed`; `explicit` names the fields the command line set, each of which must agree with the
    run); `algo_config`, if given, replaces the preset's algorithm config. A new run's folder must be
    new or empty, or a run's with `spec.overwrite` (`ownership.claim`).
    """
    saved = None
    spec.validate()
    if spec.resume is not None:
        spec, saved, algo_config = _resumed(spec, explicit)
    spec.validate()
    module, on_policy, config, tc = _configs(spec, algo_config)
    env_name = spec.env or presets.preset_env(spec.preset)
    env_opts = env_options(env_name, spec.physics_precision, spec.impl, spec.naconmax, spec.njmax)
    env = make_env(env_name, **env_opts)
    if spec.video and not hasattr(env, "mj_model"):
        raise ValueError(f"--video renders a MuJoCo task; env {env_name!r} has no MuJoCo model; allowed: --video with "
                         "walker2d, hopper, halfcheetah, ant or humanoid")
    # a resumed run's own randomization (config.json), else the spec's
    randomization = (randomize.Randomization.of_run(saved) if saved is not None
                     else randomize.resolve(spec.randomize, spec.randomize_range, spec.randomize_fields))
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
    run_dir = spec.run_dir or ownership.default_run_dir(spec.algo, spec.preset)
    if saved is None and distributed.is_primary():
        ownership.claim(run_dir, spec.overwrite)
    args = {k: (list(v) if isinstance(v := getattr(spec, k), tuple) else v) for k in DEFINING}
    resolved = {"args": args, "run_id": saved.get("run_id") if saved else ownership.new_run_id(), "algo": spec.algo, "preset": spec.preset, "env": env_name, "env_options": env_opts,
                "labels": labels, "sweep_field": sweep_field, "sweep_values": sweep_values,
                "randomization": None if randomization is None else randomization.to_dict(),
                "algo_config": runs.config_dict(config), "train_config": runs.config_dict(tc), "schedule": sched,
                "device": str(jax.devices()[0].device_kind), "packages": ckpt.package_versions(),
                "placement": {"devices": [str(d) for d in device_list], "sharded_axis": placement.axis,
                              "num_processes": jax.process_count()}}
    if saved is not None:
        runs.check_same_run(saved, resolved)
        _check_unfinished(run_dir, tc)
    return Plan(spec, module, on_policy, config, configs, cfg_axis, tc, env_name, env, labels, sweep_values, keys,
                placement, sched, run_dir, resolved, saved,
                None if randomization is None else randomization.sampler(env))


def _check_unfinished(run_dir: str, tc: Any) -> None:
    """A resumed run must have something left to do: periods to train, or a damaged summary.json to rebuild."""
    if not runs.has_checkpoint(run_dir) or not runs.summary_intact(run_dir):
        return
    done = ckpt.load_meta(runs.path(run_dir, runs.CHECKPOINT)).get("chunks_done", 0)
    if done >= tc.num_evals:
        sched = schedule(tc, tc.steps_per_iter)
        steps = sched["warmup_env_steps"] + done * sched["eval_period_env_steps"]
        raise ValueError(f"--resume {run_dir}: the run is finished ({done} evaluation periods, {steps:,} env steps "
                         f"per program); allowed: a --total-env-steps above {steps:,} to extend it")
