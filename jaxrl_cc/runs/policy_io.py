"""Load a finished run back from its folder: configs, the whole OffPolicyTrainState, and a policy.

A run folder (its format: `jaxrl_cc.runs.folder`) holds `config.json` (algo, preset, env, env_options,
labels, algo_config, train_config as plain values) and `checkpoint/` (orbax, the OffPolicyTrainState
of every program with a leading program axis, see `train.state_axes`). Restoring needs
the exact pytree structure, so it is rebuilt abstractly with `jax.eval_shape` over the same
vmapped `init` the runner used (nothing is computed or allocated):

    algo, config, tc, env, ts = load_run("runs/sac-tiny-...")   # ts leaves [n_programs, ...]
    policy, params = load_policy("runs/sac-tiny-...", program=1)
    action = policy(obs)                                          # obs [..., obs_dim] -> [..., act_dim]

Every algorithm `runner.run` trains is supported (sac, td3, ddpg, and ppo/a2c through the
on-policy loop of `jaxrl_cc.training.train_onpolicy`).
For a sweep, `algo_config` is the base config of the run; the swept field's value of each
program is `config.json`'s `sweep_values`. Action selection does not read numeric
hyperparameters, so the policy is the same either way.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from types import ModuleType
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from jaxrl_cc import algos
from jaxrl_cc.envs import randomize
from jaxrl_cc.runs import folder as runs
from jaxrl_cc.training import presets, train_onpolicy
from jaxrl_cc.runs import checkpoint as ckpt
from jaxrl_cc.common.atomic import write_bytes as write_atomic
from jaxrl_cc.envs import make_env
from jaxrl_cc.evaluation import render
from jaxrl_cc.runs.folder import from_dict as _from_dict
from jaxrl_cc.runs.folder import has_checkpoint as _has_checkpoint
from jaxrl_cc.runs.folder import read_config  # noqa: F401  (policy_io.read_config: the run folder's config.json)
from jaxrl_cc.training.train import OffPolicyTrainConfig, OffPolicyTrainState, make_train, state_axes

Policy = Callable[[jax.Array], jax.Array]


def state_template(algo: ModuleType, config: Any, tc: OffPolicyTrainConfig, env: Any, num_programs: int,
                   randomization: Any = None) -> OffPolicyTrainState:
    """Abstract (ShapeDtypeStruct) OffPolicyTrainState of `num_programs` vmapped programs, as `runner.run` builds it
    (`randomization`: the `randomize.Sampler` of a randomized run, whose envs carry perturbations)."""
    tr = (train_onpolicy.make_train if algos.is_on_policy(config) else make_train)(algo, env, randomization)
    key = jax.random.PRNGKey(0)
    axes = state_axes(jax.eval_shape(lambda k: tr.init(k, config, tc), key))
    keys = jax.ShapeDtypeStruct((num_programs, *key.shape), key.dtype)
    return jax.eval_shape(jax.vmap(lambda k: tr.init(k, config, tc), out_axes=axes), keys)


def _setup(run_dir: str) -> tuple[dict[str, Any], ModuleType, Any, Any, Any]:
    """`(config.json, algo_module, algo_config, train_config, env)` of a run folder."""
    cfg = read_config(run_dir)
    algo = presets.algo_module(cfg["algo"])
    config = _from_dict(algo.Config, cfg["algo_config"])
    tc_cls = train_onpolicy.OnPolicyTrainConfig if algos.get(cfg["algo"]).on_policy else OffPolicyTrainConfig
    return cfg, algo, config, _from_dict(tc_cls, cfg["train_config"]), make_env(cfg["env"], **runs.saved_env_options(cfg))


def load_run(run_dir: str) -> tuple[ModuleType, Any, OffPolicyTrainConfig, Any, OffPolicyTrainState]:
    """`(algo_module, algo_config, train_config, env, trainstate)` of a finished run.

    `trainstate` is the whole final OffPolicyTrainState (leaves `[n_programs, ...]`, except the
    shared `agent.step` counter, a scalar), as numpy arrays restored from `RUN_DIR/checkpoint`.
    """
    cfg, algo, config, tc, env = _setup(run_dir)
    directory = os.path.join(run_dir, "checkpoint")
    if not _has_checkpoint(run_dir):
        raise FileNotFoundError(f"run folder {run_dir!r} has no checkpoint/ (trained with --no-checkpoint?)"
                                + ("" if os.path.exists(os.path.join(run_dir, POLICY_FILE)) else
                                   f" and no {POLICY_FILE} (a slimmed run's policy)"))
    randomization = randomize.Randomization.of_run(cfg)
    target = state_template(algo, config, tc, env, len(cfg["labels"]), randomization and randomization.sampler(env))
    return algo, config, tc, env, ckpt.restore_train_state(directory, target)[0]


POLICY_FILE = runs.POLICY


def export_policy(run_dir: str) -> str:
    """Write RUN_DIR/policy.msgpack: every program's actor parameters (leaves `[n_programs, ...]`).

    It is what evaluation needs (for PPO/A2C the actor parameters hold the observation
    normalizer too), without the replay buffer, critics and optimizer states: kilobytes to a
    few megabytes instead of up to gigabytes, small enough to carry a finished run to another
    machine. `load_actor_params` reads it when the checkpoint is gone. Written atomically.
    """
    from flax import serialization

    *_, ts = load_run(run_dir)
    return write_atomic(os.path.join(run_dir, POLICY_FILE),
                        serialization.to_bytes(jax.tree.map(np.asarray, ts.agent.actor_params)))


def load_actor_params(run_dir: str) -> tuple[ModuleType, Any, Any, Any]:
    """`(algo_module, algo_config, env, actor_params)` of a finished run, actor leaves `[n_programs, ...]`.

    From RUN_DIR/checkpoint when it is there, else from RUN_DIR/policy.msgpack (`export_policy`).
    """
    path = os.path.join(run_dir, POLICY_FILE)
    if _has_checkpoint(run_dir) or not os.path.exists(path):
        algo, config, _, env, ts = load_run(run_dir)
        return algo, config, env, ts.agent.actor_params
    from flax import serialization

    cfg, algo, config, tc, env = _setup(run_dir)
    template = state_template(algo, config, tc, env, len(cfg["labels"])).agent.actor_params
    zeros = jax.tree.map(lambda s: np.zeros(s.shape, s.dtype), template)
    with open(path, "rb") as f:
        blob = f.read()
    try:
        params = serialization.from_bytes(zeros, blob)
    except (ValueError, KeyError, TypeError) as err:
        raise ValueError(f"{path!r} does not hold the actor parameters of this run's config: {err}") from None
    for got, want in zip(jax.tree.leaves(params), jax.tree.leaves(zeros)):
        if np.shape(got) != want.shape:
            raise ValueError(f"{path!r}: a leaf has shape {np.shape(got)}, the run's config needs {want.shape}")
    return algo, config, env, params


deterministic_act = algos.deterministic_act  # the policy every export and evaluation of a run plays


def policy_from_state(algo: ModuleType, config: Any, ts: OffPolicyTrainState, program: int = 0) -> tuple[Policy, Any]:
    """Deterministic policy of one program of a vmapped OffPolicyTrainState, and its actor parameters.

    `policy(obs [..., obs_dim]) -> action [..., act_dim]` in [-1, 1] (SAC: tanh of the mean;
    TD3/DDPG: the actor without exploration noise). It is a `jax.tree_util.Partial` holding
    the config and parameters as pytree leaves, so it can be passed *into* a jitted function
    (one compilation serves every program and run with the same network sizes).
    """
    return policy_from_params(algo, config, ts.agent.actor_params, program)


def policy_from_params(algo: ModuleType, config: Any, actor_params: Any, program: int = 0) -> tuple[Policy, Any]:
    """`policy_from_state` from the actor parameters alone (leaves `[n_programs, ...]`, as `load_actor_params` gives)."""
    if algos.module_of_config(config) is not algo:
        raise TypeError(f"config of type {type(config).__qualname__} does not belong to {algo.__name__}")
    n = jax.tree.leaves(actor_params)[0].shape[0]
    if isinstance(program, bool) or not isinstance(program, int) or not 0 <= program < n:
        raise ValueError(f"program={program!r} is out of range: this run has {n} program(s), 0..{n - 1}")
    params = jax.tree.map(lambda x: jnp.asarray(x[program]), actor_params)
    return jax.tree_util.Partial(deterministic_act, config, params), params


def load_policy(run_dir: str, program: int = 0) -> tuple[Policy, Any]:
    """`(policy(obs) -> deterministic action, actor_params)` of program `program` (a seed index) of a run."""
    algo, config, _, _, ts = load_run(run_dir)
    return policy_from_state(algo, config, ts, program)


def program_label(run_dir: str, program: int) -> str:
    """The runner's label of a program, e.g. `seed=1` or `seed=0,actor_lr=0.001`."""
    labels = read_config(run_dir)["labels"]
    if not 0 <= program < len(labels):
        raise ValueError(f"program={program!r} is out of range: this run has {len(labels)} program(s)")
    return labels[program]


def render_run(
    run_dir: str,
    program: int = 0,
    perturbation: str | None = None,
    severity: float = 0.0,
    num_steps: int = 1000,
    width: int = 480,
    height: int = 480,
    out_dir: str | None = None,
    frame_every: int = 4,
    filmstrip_frames: int = 8,
    seed: int = 0,
    progress: bool = True,
) -> render.RenderResult:
    """Load program `program` of the run in `run_dir` and `jaxrl_cc.evaluation.render.render_policy` it.

    The actor comes from RUN_DIR/checkpoint, or from RUN_DIR/policy.msgpack in a slimmed run
    (`load_actor_params`), so the policies committed under `benchmarks/` render too.

    Files go to `out_dir` (default `RUN_DIR/videos`), named after the algorithm and the program's label.
    """
    render.make_perturbation(perturbation, severity)  # a bad name fails before the checkpoint is read
    cfg = read_config(run_dir)
    algo, config, env, actor_params = load_actor_params(run_dir)
    policy, _ = policy_from_params(algo, config, actor_params, program)
    name = f"{cfg['algo']}_{cfg['labels'][program]}"
    return render.render_policy(policy, env, out_dir or os.path.join(run_dir, "videos"), name, perturbation,
                                severity, num_steps, width, height, frame_every, filmstrip_frames, seed, progress)
