"""The study's only contact with `jaxrl_cc.runs.runner`, `jaxrl_cc.runs.policy_io`, `jaxrl_cc.runs.export`, `jaxrl_cc.training.presets` and
`jaxrl_cc.envs.randomize`.

Every other module of `jaxrl_cc.study` reaches training, run folders and presets through the
functions here, one per call it makes, so a change of those modules' signatures is adapted in
this file alone. The calls are the ones `experiments/compare.py` made before the study moved into
the library, with the same arguments.
"""

from __future__ import annotations

from collections.abc import Callable
from types import ModuleType
from typing import Any

import jax

from jaxrl_cc import algos
from jaxrl_cc.envs import randomize
from jaxrl_cc.runs import export, folder as runs, policy_io, runner, spec
from jaxrl_cc.training import loops, presets

NonFiniteError = loops.NonFiniteError
"""What `train_run` raises when a program's training produced a non-finite value."""
POLICY_FILE = policy_io.POLICY_FILE
"""The exported policy of a run folder (`export_policy`), which a slimmed run keeps."""


# ------------------------------------------------------------------ presets
def preset_names() -> tuple[str, ...]:
    """The training presets of `jaxrl_cc.training.presets`."""
    return tuple(presets.PRESETS)


def all_algos() -> tuple[str, ...]:
    """Every algorithm `jaxrl_cc.training.presets` trains."""
    return algos.names()


def on_policy_algos() -> tuple[str, ...]:
    """The algorithms without a replay buffer."""
    return algos.names(on_policy=True)


def gymnasium_id(env_name: str) -> str:
    """The Gymnasium task that the registered env `env_name` follows ("" for none, e.g. PointMass)."""
    from jaxrl_cc.envs.base import env_factory

    return getattr(env_factory(env_name), "gymnasium_id", "")


def env_names() -> tuple[str, ...]:
    """Every registered env name."""
    from jaxrl_cc.envs.base import env_names as names

    return tuple(names())


def split_entry(entry: str, preset: str) -> tuple[str, str]:
    """`(algo, preset)` of an `--algos` entry: `ALGO` trains under the study's `preset`, `ALGO@PRESET`
    (e.g. `td3@fast`) under PRESET, so one study compares an algorithm under two presets."""
    algo, _, own = entry.partition("@")
    return algo, own or preset


def check_algo(entry: str) -> None:
    """Raise ValueError unless `entry` is `ALGO` or `ALGO@PRESET` of `jaxrl_cc.training.presets`."""
    algo, preset = split_entry(entry, "default")
    presets.algo_module(algo)
    if preset not in presets.PRESETS:
        raise ValueError(f"--algos {entry}: unknown preset {preset!r}; allowed: {', '.join(presets.PRESETS)}")


def algo_config(algo: str, preset: str) -> Any:
    """The algorithm's config (a struct dataclass) under `preset`."""
    return presets.algo_config(algo, preset)


def check_randomize(preset: str) -> None:
    """Raise ValueError unless `preset` is a domain randomization preset of `jaxrl_cc.envs.randomize`."""
    if preset not in randomize.PRESETS:
        raise ValueError(f"--randomize {preset!r} is not a preset; allowed: {', '.join(randomize.PRESETS)}")


# ------------------------------------------------------------------ training
def numeric_fields(config: Any) -> list[str]:
    """The config fields a sweep can vary."""
    return spec.numeric_fields(config)


def parse_value(text: str) -> float:
    """One value of a sweep's `FIELD=V1,V2,...`, as the runner parses it."""
    return spec.parse_value(text)


def train_run(algo: str, preset: str, num_seeds: int, seed: int, run_dir: str, time_budget_s: float | None,
              eval_every: int | None, sweep: str | None, buffer_size: int | None, physics_precision: str,
              total_env_steps: int | None, checkpoint_every: int, stop_at_return: float | None,
              eval_in_loop: bool = False, env: str | None = None, randomize: str | None = None) -> None:
    """Train a new run into `run_dir` (`runner.run`): N seeds (x the sweep's values) in one vmapped program,
    on task `env` (None: the preset's), its training envs randomized with the preset `randomize` (None: nominal)."""
    optional = {k: v for k, v in (("env", env), ("randomize", randomize)) if v is not None}
    runner.run(algo=algo, preset=preset, num_seeds=num_seeds, seed=seed, run_dir=run_dir, time_budget_s=time_budget_s,
               eval_every=eval_every, sweep=sweep, buffer_size=buffer_size, physics_precision=physics_precision,
               total_env_steps=total_env_steps, checkpoint_every=checkpoint_every, stop_at_return=stop_at_return,
               eval_in_loop=eval_in_loop, **optional)


def resume_run(run_dir: str, time_budget_s: float | None, total_env_steps: int | None, checkpoint_every: int,
               stop_at_return: float | None) -> None:
    """Finish the interrupted run in `run_dir` from its last checkpoint (`runner.run(resume=...)`)."""
    runner.run(resume=run_dir, time_budget_s=time_budget_s, total_env_steps=total_env_steps,
               checkpoint_every=checkpoint_every, stop_at_return=stop_at_return)


# ------------------------------------------------------------------ run folders and policies
def read_config(run_dir: str) -> dict[str, Any]:
    """The resolved config.json of a run folder (algo, env, labels, configs, sweep, ...)."""
    return runs.read_config(run_dir)


def export_policy(run_dir: str) -> str:
    """Write the run's actor parameters to RUN_DIR/`POLICY_FILE`; returns its path."""
    return policy_io.export_policy(run_dir)


def load_actor_params(run_dir: str) -> tuple[ModuleType, Any, Any, Any]:
    """`(algo module, algo config, env, actor parameters with leaves [S, ...])` of a finished run."""
    return policy_io.load_actor_params(run_dir)


def deterministic_policy(config: Any) -> jax.tree_util.Partial:
    """The deterministic policy `(params, obs) -> action` of an algorithm config, as a jittable `Partial`."""
    return jax.tree_util.Partial(policy_io.deterministic_act, config)


def deployed_policy(config: Any, params: Any, obs_dim: int) -> tuple[Callable[..., Any], str]:
    """One program's policy as the file a user deploys runs it (`jaxrl_cc.runs.export.deployable`), and its format:
    ONNX where jax2onnx and onnxruntime are installed, else the numpy weights."""
    fmt = export.available_format()
    return export.deployable(config, params, obs_dim, fmt), fmt


def program_policy(algo: ModuleType, config: Any, actor_params: Any, program: int) -> Callable[..., Any]:
    """The deterministic policy of one program (seed) of the run, with its parameters bound."""
    policy, _ = policy_io.policy_from_params(algo, config, actor_params, program)
    return policy
