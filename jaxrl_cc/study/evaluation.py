"""Evaluating the study's finished runs: the perturbation grid in MJX and the Gymnasium cross-check.

* `evaluate_run`: every trained seed, nominally and under every perturbation x severity of
  `jaxrl_cc.envs.robustness`, in ONE compiled call per run (`jaxrl_cc.training.evaluate.run_grid`, vmapped over
  seeds, perturbations and episodes; the same initial states in every cell). Cached in
  RUN_DIR/robustness.npz; `precompile_evaluations` compiles the grids of several runs at once.
* `evaluate_uncertainty`: the worst case over each uncertainty set of the task (`jaxrl_cc.evaluation.uncertainty`,
  the RRLS sets on Walker2d), every point of every set in one compiled call. Cached in RUN_DIR/uncertainty.npz.
* `gym_evaluate_run`: every seed's deterministic policy in Gymnasium's CPU `Walker2d-v5`
  (float64 MuJoCo) from the initial states of its first G nominal MJX episodes, played as a user
  deploys it: exported (ONNX, or the numpy weights without jax2onnx: `jaxrl_cc.runs.export`) and run by
  the JAX-free runner's loop (`jaxrl_cc.deploy.play`). Cached in RUN_DIR/gymnasium.npz.

A cache is used only if it was written with the same settings and for the same training run
(`_run_fingerprint`); `reevaluate=True` ignores it.
"""

from __future__ import annotations

import json
import os
import time
from concurrent.futures import ThreadPoolExecutor
from typing import Any, NamedTuple

import jax
import numpy as np

from jaxrl_cc.envs import robustness
from jaxrl_cc.evaluation import uncertainty
from jaxrl_cc.runs import checkpoint
from jaxrl_cc.training import evaluate
from jaxrl_cc.deploy import play
from jaxrl_cc.study import interface
from jaxrl_cc.runs.folder import finished, read_summary

EVAL_SEED_OFFSET = 20_000
"""Evaluation episode e of a study with `--seed s` resets with `split(PRNGKey(EVAL_SEED_OFFSET + s), E)[e]`."""


# ------------------------------------------------------------------ caches
def _run_fingerprint(run_dir: str) -> list[Any]:
    """What ties a cached evaluation to one training run: its env steps, training time and final returns."""
    trained = read_summary(run_dir)
    return [trained.get("env_steps_per_program"), trained.get("train_s"), trained.get("final_eval_return")]


def _read_cache(path: str, settings: dict[str, Any], time_key: str) -> dict[str, Any] | None:
    """returns/lengths/terminated and `time_key` of the npz at `path` if it was written with `settings`, else None."""
    if not os.path.exists(path):
        return None
    with np.load(path, allow_pickle=False) as z:
        if json.loads(str(z["settings"])) != settings:
            return None
        # the device that computed it (caches written before it was recorded say None)
        device = str(z["device"]) if "device" in z.files else None
        return {"returns": z["returns"], "lengths": z["lengths"], "terminated": z["terminated"],
                time_key: float(z[time_key]), "cached": True, "device": device}


def _cached_evaluation(run_dir: str, cells: list, num_episodes: int, num_steps: int, seed: int,
                       reevaluate: bool) -> tuple[dict, str, dict[str, Any] | None]:
    """`(settings, cache path, cached result or None)` of a grid evaluation of `run_dir` in RUN_DIR/robustness.npz."""
    settings = {"cells": [list(c) for c in cells], "num_episodes": num_episodes, "num_steps": num_steps, "seed": seed,
                "run": _run_fingerprint(run_dir)}
    cache = os.path.join(run_dir, "robustness.npz")
    return settings, cache, None if reevaluate else _read_cache(cache, settings, "eval_s")


# ------------------------------------------------------------------ the perturbation grid
class GridInputs(NamedTuple):
    """What a run's grid evaluation runs on: loaded once (a run's checkpoint can hold gigabytes)."""
    env: Any
    policy: Any  # jax.tree_util.Partial of policy_io.deterministic_act
    actor_params: Any  # leaves [S, ...]
    key: Any
    compiled: Any = None  # the grid's program compiled ahead of time (precompile_evaluations), or None


def _grid_inputs(run_dir: str, seed: int) -> GridInputs:
    """Load the run's actor parameters and deterministic policy, with the evaluation key of `seed`."""
    _, config, env, actor_params = interface.load_actor_params(run_dir)
    return GridInputs(env, interface.deterministic_policy(config), actor_params,
                      jax.random.PRNGKey(EVAL_SEED_OFFSET + seed))


def precompile_evaluations(run_dirs: list[str], cells_names: tuple[str, ...], num_episodes: int, num_steps: int,
                           seed: int, reevaluate: bool = False) -> dict[str, GridInputs]:
    """On an accelerator, compile the grid of every finished run still to evaluate, all at once.

    Each run's grid is its own program (its own network shapes), and an MJX grid compiles for
    about a minute on the host while the device waits; traced here one after another, they
    compile in threads (XLA compiles outside the GIL), so their compiles overlap. Returns
    `{run_dir: GridInputs}` with the compiled program, for `evaluate_run(inputs=...)`; `{}` on
    the CPU, where the host's cores also run the programs and overlapping compiles only slows
    them (as in the runner).
    """
    if jax.default_backend() == "cpu":
        return {}
    perts, cells = robustness.grid(cells_names)
    inputs, lowered = {}, {}
    for run_dir in run_dirs:
        if not finished(run_dir):
            continue
        if _cached_evaluation(run_dir, cells, num_episodes, num_steps, seed, reevaluate)[2] is not None:
            continue
        inputs[run_dir] = g = _grid_inputs(run_dir, seed)
        lowered[run_dir] = evaluate.lower_grid(g.env, g.policy, g.actor_params, g.key, perts, num_episodes, num_steps)
    if not lowered:
        return {}
    t0 = time.perf_counter()
    with ThreadPoolExecutor(max_workers=len(lowered)) as pool:
        futures = {d: pool.submit(low.compile) for d, low in lowered.items()}
        compiled = {d: inputs[d]._replace(compiled=f.result()) for d, f in futures.items()}
    print(f"compiled the evaluation grids of {len(compiled)} runs at once in {time.perf_counter() - t0:.1f} s",
          flush=True)
    return compiled


def evaluate_run(run_dir: str, cells_names: tuple[str, ...], num_episodes: int, num_steps: int, seed: int,
                 reevaluate: bool = False, inputs: GridInputs | None = None) -> dict[str, Any]:
    """Every program of the run, nominal and under the grid, in one compiled call; cached in RUN_DIR/robustness.npz.

    Returns returns/lengths/terminated `[S, P, E]` (cell 0 nominal), the cells `[P]` as
    `(perturbation, severity)`, eval_s, cached and the device. `inputs` (from
    `precompile_evaluations`) holds the run's loaded policy and its grid's program, compiled
    ahead of time; None loads the policy here and compiles the grid in `run_grid`.
    """
    perts, cells = robustness.grid(cells_names)
    settings, cache, hit = _cached_evaluation(run_dir, cells, num_episodes, num_steps, seed, reevaluate)
    if hit is not None:
        return {**hit, "cells": cells}
    g = inputs or _grid_inputs(run_dir, seed)
    s = jax.tree_util.tree_leaves(g.actor_params)[0].shape[0]
    name = interface.read_config(run_dir)["algo"]  # not algo.__name__: ddpg runs td3's module, a2c ppo's
    device = checkpoint.device_label()
    print(f"[{name}] evaluating {s} seeds x {len(cells)} cells x {num_episodes} episodes x {num_steps} steps "
          f"({s * len(cells) * num_episodes * num_steps:,} env steps) in one compiled call on "
          f"{device.split(':')[0]} (no progress is shown until it returns)", flush=True)
    t0 = time.perf_counter()
    result = evaluate.run_grid(g.env, g.policy, g.actor_params, g.key, perts, num_episodes, num_steps,
                               compiled=g.compiled)
    eval_s = time.perf_counter() - t0
    np.savez(cache, returns=result.returns, lengths=result.lengths, terminated=result.terminated,
             settings=json.dumps(settings), eval_s=eval_s, device=device)
    return {"returns": result.returns, "lengths": result.lengths, "terminated": result.terminated, "cells": cells,
            "eval_s": eval_s, "cached": False, "device": device}


# ------------------------------------------------------------------ worst case on uncertainty sets
def evaluate_uncertainty(run_dir: str, set_names: tuple[str, ...], per_dim: int, num_episodes: int, num_steps: int,
                         seed: int, reevaluate: bool = False) -> dict[str, Any]:
    """Every program of the run on the grid of each uncertainty set defined for its task (`jaxrl_cc.evaluation.uncertainty`),
    every set in one compiled call, with the episodes of the perturbation grid (the same key); cached in
    RUN_DIR/uncertainty.npz.

    Returns `{"sets": {name: {box, source, nominal (where the task's model sits in the box), coordinates [P, D],
    returns [S, P, E], terminated [S, P, E]}}, eval_s, cached, device}`; no sets where none is defined for the task.
    """
    sets = uncertainty.sets_for(interface.read_config(run_dir)["env"], set_names)
    if not sets:
        return {"sets": {}, "eval_s": 0.0, "cached": False, "device": None}
    settings = {"sets": {s.name: [list(b) for b in s.box] for s in sets}, "per_dim": per_dim,
                "num_episodes": num_episodes, "num_steps": num_steps, "seed": seed, "run": _run_fingerprint(run_dir)}
    cache = os.path.join(run_dir, "uncertainty.npz")
    if not reevaluate and os.path.exists(cache):
        with np.load(cache, allow_pickle=False) as z:
            if json.loads(str(z["settings"])) == settings:
                return {"sets": json.loads(str(z["sets"])), "eval_s": float(z["eval_s"]), "cached": True,
                        "device": str(z["device"])}
    g = _grid_inputs(run_dir, seed)
    print(f"[{interface.read_config(run_dir)['algo']}] worst case on {', '.join(s.name for s in sets)} "
          f"({per_dim} points per dimension) in one compiled call", flush=True)
    t0 = time.perf_counter()
    results = uncertainty.evaluate_sets(g.env, g.policy, g.actor_params, g.key, sets, num_episodes, num_steps,
                                        per_dim=per_dim)
    eval_s, device = time.perf_counter() - t0, checkpoint.device_label()
    out = {s.name: {"box": [list(b) for b in s.box], "source": s.source, "nominal": uncertainty.describe(s, g.env),
                    "coordinates": results[s.name].coordinates.tolist(),
                    "returns": np.asarray(results[s.name].result.returns).tolist(),
                    "terminated": np.asarray(results[s.name].result.terminated).tolist()} for s in sets}
    np.savez(cache, sets=json.dumps(out), settings=json.dumps(settings), eval_s=eval_s, device=device)
    return {"sets": out, "eval_s": eval_s, "cached": False, "device": device}


# ------------------------------------------------------------------ cross-simulator check
def gym_initial_states(env: Any, num_episodes: int, seed: int, eval_episodes: int) -> tuple[np.ndarray, np.ndarray]:
    """`(qpos [G, nq], qvel [G, nv])`: the initial states of the first G = `num_episodes` of the MJX evaluation's
    `eval_episodes` episodes (`evaluate.evaluate` resets episode e with `split(PRNGKey(20_000 + seed), E)[e]`)."""
    keys = jax.random.split(jax.random.PRNGKey(EVAL_SEED_OFFSET + seed), eval_episodes)[:num_episodes]
    start = jax.jit(jax.vmap(env.reset))(keys)
    return np.asarray(start.data.qpos), np.asarray(start.data.qvel)


def gym_evaluate_run(run_dir: str, num_episodes: int, num_steps: int, seed: int, eval_episodes: int,
                     reevaluate: bool = False) -> dict[str, Any]:
    """Every program's exported policy (`interface.deployed_policy`) in Gymnasium's Walker2d-v5, through the
    deploy runner's loop (`jaxrl_cc.deploy.play`), from the first `num_episodes` MJX initial states.

    The MJX evaluation (`evaluate_run`, `eval_episodes` E episodes) resets episode e with
    `split(PRNGKey(20_000 + seed), E)[e]`; the same keys give the same (qpos, qvel) here,
    loaded into Gymnasium (`num_episodes` <= E). Returns returns/lengths/terminated `[S, G]` and the
    `artifact` played ("onnx" or "numpy"); cached in RUN_DIR/gymnasium.npz.
    """
    if not 1 <= num_episodes <= eval_episodes:
        raise ValueError(f"gym episodes must be in 1..eval_episodes={eval_episodes}, got {num_episodes}")
    cfg = interface.read_config(run_dir)
    env_id = interface.gymnasium_id(cfg["env"])
    if not env_id:
        raise ValueError(f"{run_dir!r}: the Gymnasium check needs a run on a Gymnasium task, not {cfg['env']!r}")
    settings = {"num_episodes": num_episodes, "num_steps": num_steps, "seed": seed, "env": env_id,
                "eval_episodes": eval_episodes, "run": _run_fingerprint(run_dir)}
    cache = os.path.join(run_dir, "gymnasium.npz")
    hit = None if reevaluate else _read_cache(cache, settings, "gym_s")
    if hit is not None:
        return hit
    _, config, env, actor_params = interface.load_actor_params(run_dir)
    t0 = time.perf_counter()
    qpos, qvel = gym_initial_states(env, num_episodes, seed, eval_episodes)
    results = []
    for program in range(len(cfg["labels"])):
        params = jax.tree.map(lambda x: np.asarray(x[program]), actor_params)
        policy, artifact = interface.deployed_policy(config, params, env.observation_size)
        results.append(play.play(policy, env_id, num_episodes, seed, num_steps, initial_states=(qpos, qvel)))
    out = {k: np.stack([getattr(r, k) for r in results]) for k in ("returns", "lengths", "terminated")}
    gym_s = time.perf_counter() - t0
    np.savez(cache, **out, settings=json.dumps(settings), gym_s=gym_s, artifact=artifact)
    return {**out, "gym_s": gym_s, "cached": False, "artifact": artifact}
