"""Is a bad evaluation the mean action, or the whole policy? Every program of a run, in Gymnasium.

    python experiments/policy_health.py RUN_DIR                      # 10 episodes each way, per seed
    python experiments/policy_health.py RUN_DIR --episodes 5 --out health.json
    python -m jaxrl_cc.bench policy_health RUN_DIR                    # the same, by name

For each program (seed) of a finished Walker2d run it plays Gymnasium's CPU `Walker2d-v5`
(float64, `jaxrl_cc.evaluation.gym_eval`) twice: with the deterministic action (SAC: tanh of the mean;
TD3/DDPG: the actor; PPO: the clipped mean) and with the policy's own stochastic action (SAC: a
tanh-Gaussian sample; TD3/DDPG: the actor plus its Gaussian exploration noise; PPO: a clipped
Gaussian sample), episodes reset with seeds `seed .. seed + episodes - 1` in both. Next to them
it puts the run's last MJX evaluation (`summary.json`). A seed whose deterministic return has
collapsed while its stochastic one has not points at the mean action alone; both collapsed is
the policy itself. Host CPU only; writes its JSON to `--out` (default runs/bench/policy_health-TIMESTAMP.json).
"""

from __future__ import annotations

import functools
import os
import sys
from dataclasses import dataclass
from typing import Annotated, Any

import jax
import numpy as np
import tyro

from jaxrl_cc.common import checks
from jaxrl_cc.evaluation import gym_eval
from jaxrl_cc.runs import folder as runs, policy_io
from jaxrl_cc.bench.common import Output, write_json


@dataclass
class Args(Output):
    run_dir: tyro.conf.Positional[Annotated[str, tyro.conf.arg(metavar="RUN_DIR")]]
    """folder of a finished Walker2d run (config.json and checkpoint/ or policy.msgpack)"""
    episodes: int = 10
    """episodes per program and per mode"""
    steps: int = 1000
    """maximum episode length (Gymnasium's TimeLimit is 1000)"""
    seed: int = 100
    """first reset seed; also seeds the stochastic actions"""

    KINDS = {"episodes": "count", "steps": "count", "seed": "index"}


def _stats(r: gym_eval.GymResult) -> dict[str, Any]:
    return {"return_mean": float(r.returns.mean()), "return_std": float(r.returns.std()),
            "length_mean": float(r.lengths.mean()), "fell": float(r.terminated.mean()),
            "returns": r.returns.tolist()}


def health(run_dir: str, episodes: int = 10, steps: int = 1000, seed: int = 100) -> dict[str, Any]:
    """`{"programs": [{label, mjx_last_eval, deterministic: {...}, stochastic: {...}}], ...}`."""
    for name, v in (("episodes", episodes), ("steps", steps)):
        checks.check(name, v, "count")
    cfg = policy_io.read_config(run_dir)
    if cfg["env"] != "walker2d":
        raise ValueError(f"{run_dir!r} is a {cfg['env']!r} run; the Gymnasium check needs a walker2d run")
    algo, config, _, actor_params = policy_io.load_actor_params(run_dir)
    summary_path = os.path.join(run_dir, runs.SUMMARY)
    last = runs.read_summary(run_dir)["final_eval_return"] if os.path.exists(summary_path) else None
    det = jax.tree_util.Partial(policy_io.deterministic_act, config)
    stochastic = functools.partial(algo.act, config=config, deterministic=False)  # (params, obs, key) -> action

    programs = []
    for p, label in enumerate(cfg["labels"]):
        params = jax.tree.map(lambda x: np.asarray(x[p]), actor_params)
        d = gym_eval.evaluate_on_gymnasium(det, params, episodes, seed, steps)
        s = gym_eval.evaluate_on_gymnasium(stochastic, params, episodes, seed, steps,
                                           key=jax.random.PRNGKey(seed + 1_000_003 * (p + 1)))
        programs.append({"label": label, "mjx_last_eval": None if last is None else float(last[p]),
                         "deterministic": _stats(d), "stochastic": _stats(s)})
    return {"run_dir": run_dir, "algo": cfg["algo"], "episodes": episodes, "steps": steps, "seed": seed,
            "env": "Gymnasium Walker2d-v5 (CPU MuJoCo, float64)", "programs": programs}


def main(args: Args, argv: list[str] | None = None) -> dict[str, Any]:
    """`health` of `args.run_dir`, printed as a table; `argv` (default this process's) the command's arguments."""
    out = health(args.run_dir, args.episodes, args.steps, args.seed)
    out["command"] = "python " + " ".join([sys.argv[0], *(sys.argv[1:] if argv is None else argv)])
    import gymnasium
    import mujoco

    from jaxrl_cc.runs import checkpoint

    out["host"] = {"policy_device": "cpu", "packages": {**checkpoint.package_versions(),
                                                        "gymnasium": gymnasium.__version__, "mujoco_c": mujoco.__version__}}
    print(f"{'program':>12} {'MJX last eval':>14} {'det. return':>16} {'stoch. return':>16} {'det. fell':>9}")
    for p in out["programs"]:
        d, s = p["deterministic"], p["stochastic"]
        mjx = "-" if p["mjx_last_eval"] is None else f"{p['mjx_last_eval']:.0f}"
        print(f"{p['label']:>12} {mjx:>14} {d['return_mean']:>9.0f} ± {d['return_std']:<4.0f}"
              f" {s['return_mean']:>9.0f} ± {s['return_std']:<4.0f} {d['fell']:>9.0%}")
    write_json(args.out, out)
    return out
