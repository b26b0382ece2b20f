"""A run's deterministic policy as a file that runs without JAX: ONNX, or numpy weights.

    export("runs/sac-...", "onnx")                  # -> [RUN_DIR/policy.onnx, RUN_DIR/policy.onnx.json]
    export("runs/sac-...", "numpy", program=2)      # -> [RUN_DIR/policy_program2.npz, ...npz.json]
    export("runs/sac-...", "msgpack")               # -> [RUN_DIR/policy.msgpack]: every program, for JAX

Each file holds one program (a seed, or a seed x sweep value: config.json's labels, in order) of a run,
`program` 0 by default. The actor is `policy_io.deterministic_act` with the observation normalizer folded
in (off-policy `actor_params["obs_norm"]` with `normalize_obs`, PPO/A2C's statistics with
`normalize_observations`), `obs [batch, obs_dim] float32 -> action [batch, act_dim] float32` in
[-1, 1]: the action that the env's `step` takes as it is (MuJoCo clamps it to the control range,
which the metadata records), so no scaling is left outside the file.

* `onnx`: the actor traced by jax2onnx (input `obs`, output `action`, a dynamic batch axis).
* `numpy`: the weights in an npz; `jaxrl_cc.deploy.policy.forward` is their forward pass.

Beside each file, PATH.json (`metadata`) names the env and its Gymnasium task, the observation
layout, the action bounds, the algorithm and the program. An actor trained with `bf16` matrix products
runs in float32 in both files (ONNX has no bfloat16 matrix product on onnxruntime's CPU), so its
actions differ from the JAX policy's by up to ~1e-2; the metadata says so (`compute`).
"""

from __future__ import annotations

import logging
import os
import warnings
from importlib import metadata as _metadata
from typing import Any

import numpy as np

from jaxrl_cc.algos import normalize
from jaxrl_cc.runs import policy_io
from jaxrl_cc.deploy import policy as deployed
from jaxrl_cc.common import atomic
from jaxrl_cc.common.atomic import write_bytes as write_atomic

FORMATS = ("onnx", "numpy", "msgpack")
SUFFIX = {"onnx": ".onnx", "numpy": ".npz", "msgpack": ".msgpack"}
HEADS = {"jaxrl_cc.algos.sac": "tanh_mean", "jaxrl_cc.algos.td3": "tanh", "jaxrl_cc.algos.ppo": "clip"}
"""The output head of each algorithm module's deterministic actor (`jaxrl_cc.deploy.policy.HEADS`)."""


# ------------------------------------------------------------------ the two formats
def onnx_bytes(config: Any, params: Any, obs_dim: int) -> bytes:
    """The serialized ONNX model of the deterministic actor of one program's `params` (jax2onnx)."""
    import jax

    logging.getLogger("jax2onnx").setLevel(logging.ERROR)  # its plugins for other libraries warn on import
    policy = jax.tree_util.Partial(policy_io.deterministic_act, config, params)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)  # of the jax names its plugins look up
        import jax2onnx

        model = jax2onnx.to_onnx(lambda obs: policy(obs), [("batch", obs_dim)], model_name="jaxrl_cc_policy",
                                 input_names=[deployed.ONNX_INPUT], output_names=[deployed.ONNX_OUTPUT])
    return model.SerializeToString()


def _actor_parts(config: Any, params: Any) -> tuple[dict, Any, str, bool, str]:
    """`(MLP params, RunningStats or None, activation, layer_norm, head)` of one program's actor."""
    from jaxrl_cc import algos

    name = algos.module_of_config(config).__name__
    if name not in HEADS:
        raise ValueError(f"--format numpy: {name} has no numpy forward pass (allowed: sac, td3, ddpg, ppo, a2c); "
                         "use --format onnx")
    if name == "jaxrl_cc.algos.ppo":
        stats = params.obs_norm if config.normalize_observations else None
        return params.net["params"]["MLP_0"], stats, config.activation, False, HEADS[name]
    stats = params["obs_norm"] if config.normalize_obs else None
    return params["params"]["MLP_0"], stats, "relu", config.layer_norm, HEADS[name]


def numpy_weights(config: Any, params: Any) -> dict[str, np.ndarray]:
    """The npz arrays of one program's actor, for `jaxrl_cc.deploy.policy.forward` (float32)."""
    import flax.linen as nn

    mlp, stats, activation, layer_norm, head = _actor_parts(config, params)
    f32 = lambda x: np.asarray(x, np.float32)  # noqa: E731
    dense = sorted((k for k in mlp if k.startswith("Dense_")), key=lambda k: int(k.split("_")[1]))
    w = {"num_layers": np.int64(len(dense)), "activation": np.str_(activation), "head": np.str_(head)}
    for i, k in enumerate(dense):
        w[f"kernel_{i}"], w[f"bias_{i}"] = f32(mlp[k]["kernel"]), f32(mlp[k]["bias"])
        if layer_norm and i < len(dense) - 1:
            norm = mlp[f"LayerNorm_{i}"]
            w[f"ln_scale_{i}"], w[f"ln_bias_{i}"] = f32(norm["scale"]), f32(norm["bias"])
            w["ln_eps"] = f32(nn.LayerNorm.epsilon)
    if stats is not None:
        w.update(obs_mean=f32(stats.mean), obs_var=f32(stats.var), obs_eps=f32(normalize.EPS),
                 obs_clip=f32(normalize.CLIP))
    return w


def npz_bytes(weights: dict[str, np.ndarray]) -> bytes:
    """`weights` as the bytes of an uncompressed npz."""
    import io

    buf = io.BytesIO()
    np.savez(buf, **weights)
    return buf.getvalue()


def available_format() -> str:
    """"onnx" where jax2onnx and onnxruntime are installed (the `dev` extra), else "numpy"."""
    return "onnx" if package_version("jax2onnx") and package_version("onnxruntime") else "numpy"


def deployable(config: Any, params: Any, obs_dim: int, fmt: str) -> deployed.DeployedPolicy:
    """One program's policy as `jaxrl_cc.deploy` runs the file of format `fmt`, built in memory (no metadata)."""
    if fmt == "onnx":
        return deployed.DeployedPolicy(deployed.onnx_act(onnx_bytes(config, params, obs_dim)), {})
    return deployed.DeployedPolicy(deployed.numpy_act(numpy_weights(config, params)), {})


# ------------------------------------------------------------------ what the metadata says
def observation_layout(env: Any) -> list[str]:
    """One label per observation entry `[obs_dim]`: `qpos JOINT` / `qvel JOINT` (a multi-coordinate joint's
    entries `JOINT[i]`) for a MuJoCo task's positions and velocities, `extra[k]` for the parts after them;
    `obs[i]` for an env without a MuJoCo model (PointMass: its position)."""
    model = getattr(env, "mj_model", None)
    if model is None:
        return [f"obs[{i}]" for i in range(env.observation_size)]
    import mujoco

    def labels(kind: str, size: int, adr: np.ndarray) -> list[str]:
        out = []
        for i in range(size):
            j = int(np.flatnonzero(adr <= i)[-1])
            name = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_JOINT, j) or f"joint{j}"
            width = (adr[j + 1] if j + 1 < len(adr) else size) - adr[j]
            out.append(f"{kind} {name}" + (f"[{i - adr[j]}]" if width > 1 else ""))
        return out

    qpos = labels("qpos", model.nq, model.jnt_qposadr)
    qpos = qpos[env.excluded_coordinates:] if env.exclude_current_positions_from_observation else qpos
    parts = qpos + labels("qvel", model.nv, model.jnt_dofadr)
    return parts + [f"extra[{k}]" for k in range(env.observation_size - len(parts))]


def action_bounds(env: Any) -> tuple[list[float], list[float]]:
    """`(low, high)` `[act_dim]` the env clamps an action to: a MuJoCo task's control range, else [-1, 1]."""
    model = getattr(env, "mj_model", None)
    if model is None:
        return [-1.0] * env.action_size, [1.0] * env.action_size
    limited = np.asarray(model.actuator_ctrllimited, bool)
    low = np.where(limited, model.actuator_ctrlrange[:, 0], -np.inf)
    high = np.where(limited, model.actuator_ctrlrange[:, 1], np.inf)
    return low.tolist(), high.tolist()


def package_version(name: str) -> str | None:
    """The installed version of distribution `name`, or None where it is not installed."""
    try:
        return _metadata.version(name)
    except _metadata.PackageNotFoundError:
        return None


def metadata(run_dir: str, cfg: dict[str, Any], env: Any, config: Any, program: int, fmt: str) -> dict[str, Any]:
    """What PATH.json says about an exported policy (`jaxrl_cc.deploy.policy.read_meta` reads it)."""
    from jaxrl_cc.runs.folder import saved_env_options

    low, high = action_bounds(env)
    bf16 = bool(getattr(config, "bf16", False))
    return {
        "format": fmt, "algo": cfg["algo"], "preset": cfg.get("preset"), "run_dir": os.path.abspath(run_dir),
        "program": program, "label": cfg["labels"][program],
        "env": {"name": cfg["env"], "gymnasium_id": getattr(env, "gymnasium_id", "") or None,
                "options": saved_env_options(cfg)},
        "observation": {"size": int(env.observation_size), "dtype": "float32", "layout": observation_layout(env),
                        "normalizer": "folded in" if _normalizes(config) else "none"},
        "action": {"size": int(env.action_size), "dtype": "float32", "range": [-1.0, 1.0], "low": low, "high": high,
                   "scaling": "none: the env takes the action as it is and clamps it to [low, high]"},
        "io": {"input": deployed.ONNX_INPUT, "output": deployed.ONNX_OUTPUT, "shape": ["batch", "size"]},
        "compute": "float32" + (" (trained with bf16 matrix products: actions differ by up to ~1e-2)" if bf16 else ""),
        "versions": {k: package_version(k) for k in ("jaxrl_cc", "jax", "flax", "jax2onnx", "onnx", "numpy")},
    }


def _normalizes(config: Any) -> bool:
    return bool(getattr(config, "normalize_obs", False) or getattr(config, "normalize_observations", False))


# ------------------------------------------------------------------ a run folder's export
def default_path(run_dir: str, fmt: str, program: int) -> str:
    """RUN_DIR/policy.onnx (or .npz) for program 0, RUN_DIR/policy_programP.onnx for program P."""
    stem = "policy" if program == 0 else f"policy_program{program}"
    return os.path.join(run_dir, stem + SUFFIX[fmt])


def check_export(run_dir: str, fmt: str, program: Any, out: str | None, overwrite: bool) -> str:
    """The file to write, after every check that needs nothing loaded; ValueError naming the bad parameter."""
    if fmt not in FORMATS:
        raise ValueError(f"--format {fmt!r} is not allowed: one of {', '.join(FORMATS)}")
    if fmt == "msgpack" and out is not None:
        raise ValueError(f"--out {out!r} does not apply to --format msgpack: it writes RUN_DIR/{policy_io.POLICY_FILE}")
    labels = policy_io.read_config(run_dir)["labels"]
    if isinstance(program, bool) or not isinstance(program, int) or not 0 <= program < len(labels):
        raise ValueError(f"--program {program!r} is out of range: this run has {len(labels)} program(s), "
                         f"0..{len(labels) - 1} ({', '.join(labels)})")
    msgpack = os.path.join(run_dir, policy_io.POLICY_FILE)
    path = out or (msgpack if fmt == "msgpack" else default_path(run_dir, fmt, program))
    if not path.endswith(SUFFIX[fmt]):
        raise ValueError(f"--out {path!r} must end with {SUFFIX[fmt]} for --format {fmt}")
    if not os.path.isdir(os.path.dirname(os.path.abspath(path))):
        raise ValueError(f"--out {path!r}: the folder {os.path.dirname(os.path.abspath(path))!r} does not exist")
    for p in (path,) if fmt == "msgpack" else (path, path + deployed.META_SUFFIX):
        if os.path.exists(p) and not overwrite:
            raise ValueError(f"{p!r} exists: pass --overwrite to replace it, or --out another file")
    if fmt == "onnx":
        for module in ("jax2onnx", "onnxruntime"):
            if package_version(module) is None:
                raise ValueError(f"--format onnx needs {module}: pip install -e '.[dev]' (or use --format numpy)")
    return path


def export(run_dir: str, fmt: str = "onnx", program: int = 0, out: str | None = None,
           overwrite: bool = False) -> list[str]:
    """Write program `program`'s policy in format `fmt` and its metadata; returns `[file, file.json]`
    (`msgpack`: `policy_io.export_policy`, every program, no metadata).

    The file is `out`, or `default_path`; an existing one is replaced only with `overwrite`. Both
    are written atomically (`jaxrl_cc.common.atomic`), the metadata last.
    """
    path = check_export(run_dir, fmt, program, out, overwrite)
    if fmt == "msgpack":  # every program's actor parameters, the form JAX reads back (load_actor_params)
        return [policy_io.export_policy(run_dir)]
    algo, config, env, actor_params = policy_io.load_actor_params(run_dir)
    _, params = policy_io.policy_from_params(algo, config, actor_params, program)
    if fmt == "onnx":
        blob = onnx_bytes(config, params, env.observation_size)
    else:
        blob = npz_bytes(numpy_weights(config, params))
    meta = metadata(run_dir, policy_io.read_config(run_dir), env, config, program, fmt)
    write_atomic(path, blob)
    atomic.write_json(path + deployed.META_SUFFIX, meta)
    return [path, path + deployed.META_SUFFIX]
