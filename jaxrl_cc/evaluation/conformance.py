"""Teacher-forced conformance of the MJX tasks against Gymnasium's CPU v5 tasks (float64): Walker2d-v5 by
default, any other Gymnasium MuJoCo task by its id (`env_id`, e.g. "Hopper-v5").

Two checks, both on states that Gymnasium itself produced:

* one step: each reference state is loaded with `reset_to` (Gymnasium's `set_state` after
  `mj_resetData`, so the solver's warm start is zero on both sides) and stepped once with the
  reference action; observation, reward and `terminated` are compared (`one_step_errors`);
* open loop: B episodes start from reset-noise states and follow the same action sequence for
  T steps on both sides, with no correction in between, so errors compound (`open_loop_errors`).

The Gymnasium side (`collect_states`, `step_from`, `gym_open_loop`) needs `gymnasium[mujoco]`;
`benchmarks/data/gym_reference.npz` holds 256 one-step references for machines without it
(`experiments/make_gym_reference.py` writes it).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np


# ---------------------------------------------------------------- the Gymnasium side (CPU, float64)
def load_state(genv: Any, qpos: np.ndarray, qvel: np.ndarray) -> None:
    """Gymnasium `set_state` after `mj_resetData`, so the solver warm start is zero as in `reset_to`."""
    import mujoco

    u = genv.unwrapped
    mujoco.mj_resetData(u.model, u.data)
    u.set_state(qpos, qvel)


def collect_states(n: int, seed: int = 0, action_scale: float = 1.5, env_id: str = "Walker2d-v5",
                   every: int = 7) -> dict[str, np.ndarray]:
    """`n` states visited by Gymnasium rollouts under varied actions, plus the action to apply next.

    Actions mix uniform noise in +-action_scale (so some lie outside [-1, 1]) with slow
    sinusoids (so the walker leans, lifts its feet and falls, reaching varied contacts); one
    state of every `every` steps is kept. Returns dict of arrays: qpos [n, nq], qvel [n, nv],
    action [n, nu] (Walker2d: 9, 9, 6).
    """
    import gymnasium as gym

    rng = np.random.default_rng(seed)
    genv = gym.make(env_id)
    genv.reset(seed=seed)
    u = genv.unwrapped
    nu = genv.action_space.shape[0]
    out: dict[str, list] = {"qpos": [], "qvel": [], "action": []}
    t = 0
    phase = rng.uniform(0, 2 * np.pi, nu)
    while len(out["qpos"]) < n:
        a = 0.8 * np.sin(0.05 * t + phase) + rng.uniform(-action_scale, action_scale, nu) * 0.6
        if t % every == every // 2:
            out["qpos"].append(u.data.qpos.copy())
            out["qvel"].append(u.data.qvel.copy())
            out["action"].append(a.astype(np.float32))
        _, _, term, trunc, _ = genv.step(a)
        t += 1
        if term or trunc:
            genv.reset(seed=int(rng.integers(1 << 30)))
            phase = rng.uniform(0, 2 * np.pi, nu)
    genv.close()
    return {k: np.stack(v) for k, v in out.items()}


def step_from(qpos: np.ndarray, qvel: np.ndarray, actions: np.ndarray, env_id: str = "Walker2d-v5"):
    """Gymnasium's (obs [T, obs], reward [T], terminated [T], infos) stepping `actions` [T, nu] from (qpos, qvel)."""
    import gymnasium as gym

    genv = gym.make(env_id)
    genv.reset(seed=0)
    load_state(genv, qpos, qvel)
    obs, rew, term, info = [], [], [], []
    for a in actions:
        o, r, te, _, inf = genv.step(np.asarray(a, np.float64))
        obs.append(o)
        rew.append(r)
        term.append(te)
        info.append(inf)
    genv.close()
    return np.stack(obs), np.asarray(rew), np.asarray(term), info


def gym_one_step(states: dict[str, np.ndarray], env_id: str = "Walker2d-v5") -> dict[str, np.ndarray]:
    """`states` (qpos [N, nq], qvel [N, nv], action [N, nu]) with Gymnasium's obs [N, obs], reward [N] and
    terminated [N] of one step from each: the arrays `one_step_errors` takes."""
    steps = [step_from(q, v, a[None], env_id=env_id)
             for q, v, a in zip(states["qpos"], states["qvel"], states["action"])]
    return {**states, "obs": np.stack([s[0][0] for s in steps]), "reward": np.asarray([s[1][0] for s in steps]),
            "terminated": np.asarray([s[2][0] for s in steps], np.float32)}


def open_loop_inputs(num: int, horizon: int, seed: int = 7, noise: float = 5e-3, action_scale: float = 1.2,
                     env_id: str = "Walker2d-v5") -> dict[str, np.ndarray]:
    """Start states (uniform noise of `noise` around the task's qpos0, velocities likewise) and actions for `num`
    open-loop episodes of the Gymnasium task `env_id`.

    Returns qpos0 [num, nq], qvel0 [num, nv], actions [horizon, num, nu] (uniform in +-action_scale;
    Walker2d: 9, 9, 6).
    """
    import gymnasium as gym

    genv = gym.make(env_id)
    model = genv.unwrapped.model
    qpos_init, nv, nu = np.asarray(model.qpos0, np.float64), model.nv, model.nu
    genv.close()
    rng = np.random.default_rng(seed)
    return {
        "qpos0": qpos_init + rng.uniform(-noise, noise, (num, qpos_init.size)),
        "qvel0": rng.uniform(-noise, noise, (num, nv)),
        "actions": rng.uniform(-action_scale, action_scale, (horizon, num, nu)).astype(np.float32),
    }


def gym_open_loop(inputs: dict[str, np.ndarray], env_id: str = "Walker2d-v5") -> dict[str, np.ndarray]:
    """Gymnasium's obs [T, B, obs], reward [T, B], terminated [T, B] for `open_loop_inputs`."""
    obs, rew, term = [], [], []
    for b in range(inputs["qpos0"].shape[0]):
        o, r, t, _ = step_from(inputs["qpos0"][b], inputs["qvel0"][b], inputs["actions"][:, b], env_id=env_id)
        obs.append(o), rew.append(r), term.append(t)
    return {"obs": np.stack(obs, 1), "reward": np.stack(rew, 1), "terminated": np.stack(term, 1).astype(np.float32)}


# ---------------------------------------------------------------- our side, and the comparison
def batched_step(env: Any) -> Callable:
    """`jax.jit(jax.vmap(env.step))`, the program both checks run, with its inputs committed to the default device.

    jit compiles apart the programs for committed inputs (what a jitted call returns) and uncommitted ones
    (fresh arrays, `reset_to`'s eager outputs): committing them makes a reset state and a stepped one share
    one compiled program instead of two.
    """
    jitted, device = jax.jit(jax.vmap(env.step)), jax.devices()[0]

    def step(state: Any, action: jax.Array) -> Any:
        return jitted(*jax.device_put((state, action), device))

    return step


def _error_stats(obs_err: np.ndarray, rew_err: np.ndarray, obs_scaled: np.ndarray) -> dict[str, float]:
    return {"obs_max_abs_err": float(obs_err.max()), "obs_p99_abs_err": float(np.quantile(obs_err, 0.99)),
            "obs_median_abs_err": float(np.median(obs_err)), "obs_p99_scaled_err": float(np.quantile(obs_scaled, 0.99)),
            "obs_median_scaled_err": float(np.median(obs_scaled)),
            "reward_max_abs_err": float(rew_err.max()), "reward_p99_abs_err": float(np.quantile(rew_err, 0.99)),
            "reward_median_abs_err": float(np.median(rew_err))}


def _obs_errors(obs: np.ndarray, gym_obs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per state, the max over the observation's components [...] of |ours - Gymnasium's|, and of the same
    scaled by max(1, |Gymnasium's|) (float32's rounding is relative: Humanoid's contact forces reach ~2,000)."""
    err = np.abs(np.asarray(obs, np.float64) - gym_obs)
    return err.max(axis=-1), (err / np.maximum(1.0, np.abs(gym_obs))).max(axis=-1)


def one_step_errors(env: Any, ref: dict[str, np.ndarray], step: Callable | None = None) -> dict[str, Any]:
    """One step from each reference state: error statistics against Gymnasium.

    ref: qpos [N, nq], qvel [N, nv], action [N, nu], obs [N, obs], reward [N], terminated [N]
    (the arrays of `gym_reference.npz`). Errors are absolute; obs errors are the max over the
    observation's components per state, then the max / 99th percentile / median over states.
    """
    step = batched_step(env) if step is None else step
    start = jax.vmap(env.reset_to)(jnp.asarray(ref["qpos"], jnp.float32), jnp.asarray(ref["qvel"], jnp.float32))
    out = jax.device_get(step(start, jnp.asarray(ref["action"], jnp.float32)))
    obs_err, obs_scaled = _obs_errors(out.obs, ref["obs"])
    rew_err = np.abs(np.asarray(out.reward, np.float64) - ref["reward"])
    agree = np.asarray(out.terminated) == np.asarray(ref["terminated"])
    return {"num_states": int(len(rew_err)), **_error_stats(obs_err, rew_err, obs_scaled),
            "terminated_agree": int(agree.sum()), "terminated_agreement": float(agree.mean())}


def open_loop_errors(env: Any, inputs: dict[str, np.ndarray], gym: dict[str, np.ndarray],
                     step: Callable | None = None) -> dict[str, Any]:
    """`inputs`' episodes stepped open loop on our env against Gymnasium's (`gym_open_loop`).

    Returns the statistics over all steps and episodes, the max obs error at each step
    (`obs_max_abs_err_per_step`, [T]) and how many (step, episode) pairs agree on `terminated`.
    """
    step = batched_step(env) if step is None else step
    state = jax.vmap(env.reset_to)(jnp.asarray(inputs["qpos0"], jnp.float32), jnp.asarray(inputs["qvel0"], jnp.float32))
    obs, rew, term = [], [], []
    for a in inputs["actions"]:
        state = step(state, jnp.asarray(a))
        out = jax.device_get((state.obs, state.reward, state.terminated))
        obs.append(out[0]), rew.append(out[1]), term.append(out[2])
    obs_err, obs_scaled = _obs_errors(obs, gym["obs"])  # [T, B]
    rew_err = np.abs(np.asarray(rew, np.float64) - gym["reward"])
    agree = np.asarray(term) == gym["terminated"]
    return {"num_episodes": int(obs_err.shape[1]), "horizon": int(obs_err.shape[0]),
            **_error_stats(obs_err, rew_err, obs_scaled),
            "obs_max_abs_err_per_step": [float(x) for x in obs_err.max(axis=1)],
            "obs_max_scaled_err_per_step": [float(x) for x in obs_scaled.max(axis=1)],
            "obs_median_scaled_err_per_step": [float(x) for x in np.median(obs_scaled, axis=1)],
            "terminated_agree": int(agree.sum()), "terminated_pairs": int(agree.size)}


# ---------------------------------------------------------------- the table of docs/environment.md
TABLE_HEADER = ("| task | implementation | one step: obs p99 | obs p99, scaled | reward p99 | 20 steps open loop: "
                "obs median, scaled | obs p99, scaled | reward median |\n|---|---|---|---|---|---|---|---|")


def table(records: list[dict[str, Any]]) -> str:
    """The markdown table of conformance `records` (each: task, impl, default, one_step and open_loop statistics as
    `one_step_errors` and `open_loop_errors` give them), one row per task and implementation, the task's default
    in bold. Scaled errors divide by max(1, |Gymnasium's value|)."""
    rows = [TABLE_HEADER]
    for r in sorted(records, key=lambda r: (r["task_order"], r["impl"])):
        one, loop = r["one_step"], r["open_loop"]
        impl = f"**{r['impl']}** (default)" if r["default"] else r["impl"]
        cells = [one["obs_p99_abs_err"], one["obs_p99_scaled_err"], one["reward_p99_abs_err"],
                 loop["obs_median_scaled_err"], loop["obs_p99_scaled_err"], loop["reward_median_abs_err"]]
        rows.append(f"| {r['gymnasium_id']} | {impl} | " + " | ".join(f"{x:.1e}" for x in cells) + " |")
    return "\n".join(rows)
