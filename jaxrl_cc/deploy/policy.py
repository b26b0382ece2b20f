"""An exported policy without JAX: `load(path)` for `policy.onnx` (onnxruntime) or `policy.npz` (numpy).

    policy = load("runs/sac-.../policy.onnx")     # or policy.npz
    action = policy(obs)      # obs [obs_dim] or [E, obs_dim] -> action [act_dim] or [E, act_dim], float32 in [-1, 1]
    policy.meta["env"]["gymnasium_id"]             # PATH.json beside the file: env, observation layout, action bounds

Both files hold the deterministic actor with its observation normalizer folded in (`jaxrl_cc.runs.export`
writes them). The npz holds the weights, and `forward` below is its whole forward pass: normalize,
dense layers (with LayerNorm where the actor has it), the activation, and the algorithm's output
head: `tanh` (TD3/DDPG), `tanh_mean` (SAC: tanh of the first half, the Gaussian's mean) or `clip`
(PPO/A2C: the mean clipped to [-1, 1]).
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Callable
from typing import Any, NamedTuple

import numpy as np

META_SUFFIX = ".json"
ONNX_INPUT, ONNX_OUTPUT = "obs", "action"
SUFFIXES = (".onnx", ".npz")


def _gelu(x: np.ndarray) -> np.ndarray:  # the tanh approximation, as jax.nn.gelu's default
    return 0.5 * x * (1.0 + np.tanh(np.float32(math.sqrt(2.0 / math.pi)) * (x + np.float32(0.044715) * x**3)))


ACTIVATIONS: dict[str, Callable[[np.ndarray], np.ndarray]] = {
    "relu": lambda x: np.maximum(x, 0), "tanh": np.tanh, "silu": lambda x: x / (1 + np.exp(-x)),
    "swish": lambda x: x / (1 + np.exp(-x)), "elu": lambda x: np.where(x > 0, x, np.expm1(np.minimum(x, 0))),
    "gelu": _gelu}
HEADS: dict[str, Callable[[np.ndarray], np.ndarray]] = {
    "tanh": np.tanh, "tanh_mean": lambda x: np.tanh(x[..., : x.shape[-1] // 2]), "clip": lambda x: np.clip(x, -1, 1)}


def _layer_norm(x: np.ndarray, scale: np.ndarray, bias: np.ndarray, eps: np.ndarray) -> np.ndarray:
    """LayerNorm over the last axis of `x [E, width]` with a learned scale and offset `[width]`."""
    mean = x.mean(-1, keepdims=True)
    return (x - mean) / np.sqrt(np.square(x - mean).mean(-1, keepdims=True) + eps) * scale + bias


def forward(w: dict[str, np.ndarray], obs: np.ndarray) -> np.ndarray:
    """The actor of the npz's arrays `w`: `obs [E, obs_dim] -> action [E, act_dim]`, float32."""
    x = np.asarray(obs, np.float32)
    if "obs_mean" in w:  # the running statistics: clip((obs - mean) / sqrt(var + eps), -clip, clip)
        x = np.clip((x - w["obs_mean"]) / np.sqrt(w["obs_var"] + w["obs_eps"]), -w["obs_clip"], w["obs_clip"])
    layers, act = int(w["num_layers"]), ACTIVATIONS[str(w["activation"])]
    for i in range(layers):
        x = x @ w[f"kernel_{i}"] + w[f"bias_{i}"]
        if i < layers - 1:
            x = act(_layer_norm(x, w[f"ln_scale_{i}"], w[f"ln_bias_{i}"], w["ln_eps"]) if f"ln_scale_{i}" in w else x)
    return HEADS[str(w["head"])](x).astype(np.float32)


class DeployedPolicy(NamedTuple):
    """A loaded policy: `act(obs [E, obs_dim] float32) -> action [E, act_dim] float32` and its metadata."""

    act: Callable[[np.ndarray], np.ndarray]
    meta: dict[str, Any]

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        obs = np.asarray(obs, np.float32)
        return self.act(obs[None])[0] if obs.ndim == 1 else self.act(obs)


def onnx_act(model: bytes) -> Callable[[np.ndarray], np.ndarray]:
    """The batched forward pass of an ONNX model (its input `obs [batch, obs_dim]`), on onnxruntime's CPU."""
    import onnxruntime

    session = onnxruntime.InferenceSession(model, providers=["CPUExecutionProvider"])
    return lambda obs: session.run([ONNX_OUTPUT], {ONNX_INPUT: np.asarray(obs, np.float32)})[0]


def numpy_act(weights: dict[str, np.ndarray]) -> Callable[[np.ndarray], np.ndarray]:
    """The batched forward pass of the npz's arrays (`forward`)."""
    return lambda obs: forward(weights, obs)


def read_meta(path: str) -> dict[str, Any]:
    """The metadata beside an exported policy (`PATH.json`): env, observation layout, action bounds, program."""
    with open(path + META_SUFFIX, encoding="utf-8") as f:
        return json.load(f)


def check_path(path: str) -> None:
    """Raise ValueError naming `path` unless it is an existing .onnx or .npz policy file with its metadata."""
    if not path.endswith(SUFFIXES):
        raise ValueError(f"policy {path!r} must be a .onnx or .npz file (written by experiments/export.py)")
    for p in (path, path + META_SUFFIX):
        if not os.path.isfile(p):
            raise ValueError(f"policy {path!r}: {p!r} does not exist")


def load(path: str) -> DeployedPolicy:
    """The policy in `path` (.onnx or .npz) with its metadata (`read_meta`)."""
    check_path(path)
    if path.endswith(".onnx"):
        with open(path, "rb") as f:
            return DeployedPolicy(onnx_act(f.read()), read_meta(path))
    with np.load(path, allow_pickle=False) as z:
        weights = {k: z[k] for k in z.files}
    return DeployedPolicy(numpy_act(weights), read_meta(path))
