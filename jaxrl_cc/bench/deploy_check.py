"""Finished runs' exported policies against their committed Gymnasium cross-check.

    python -m jaxrl_cc.bench deploy_check benchmarks/td3_walker2d_8min_h100 ...   # runs/bench/deploy_check-TIMESTAMP.json
    python -m jaxrl_cc.bench deploy_check RUN_DIR ... --commit                  # benchmarks/deploy_check_h100.json

For each run folder (left as it is: a copy is used), the study's Gymnasium check is played again with
the settings of its cached `gymnasium.npz` (`study.evaluation.gym_evaluate_run`, reevaluated), now
through each program's exported ONNX policy and the deploy runner's loop; the record puts every
seed's returns beside the cached ones (which the JAX policy gave where the cache was made) and beside
the JAX policy's on this host (`gym_eval`), for the closed loop amplifies any difference of float32
rounding or MuJoCo version over 1,000 steps. Then program 0 is exported to
`policy.onnx` and played by the runner (`jaxrl_cc.deploy.run`, its own resets, seeds 0..E-1).
"""

from __future__ import annotations

import json
import os
import shutil
import sys
import tempfile
from dataclasses import dataclass
from typing import Annotated, Any

import numpy as np
import tyro

from jaxrl_cc.runs import export
from jaxrl_cc.deploy import run as deploy_run
from jaxrl_cc.bench.common import Output, write_json


@dataclass
class Args(Output):
    run_dirs: tyro.conf.Positional[Annotated[tuple[str, ...], tyro.conf.arg(metavar="RUN_DIR")]] = ()
    """finished Walker2d run folders with a cached gymnasium.npz (the study's check)"""
    episodes: int = 10
    """episodes of the runner's own play of program 0"""

    COMMITTED = "benchmarks/deploy_check_h100.json"
    KINDS = {"episodes": "count"}

    def check(self) -> None:
        for d in self.run_dirs:
            if not os.path.isfile(os.path.join(d, "gymnasium.npz")):
                raise ValueError(f"run_dirs: {d!r} has no gymnasium.npz; allowed: finished runs the study checked")
        if not self.run_dirs:
            raise ValueError("run_dirs=() is invalid; allowed: one or more run folders")


def check_run(run_dir: str, episodes: int) -> dict[str, Any]:
    """The cached cross-check of `run_dir` beside the same episodes played from its ONNX export."""
    from jaxrl_cc.study import evaluation

    with np.load(os.path.join(run_dir, "gymnasium.npz"), allow_pickle=False) as z:
        cached, settings = {k: z[k] for k in ("returns", "lengths")}, json.loads(str(z["settings"]))
    with tempfile.TemporaryDirectory() as tmp:
        copy = shutil.copytree(run_dir, os.path.join(tmp, "run"), ignore=shutil.ignore_patterns("gymnasium.npz"))
        again = evaluation.gym_evaluate_run(copy, settings["num_episodes"], settings["num_steps"], settings["seed"],
                                            settings["eval_episodes"], reevaluate=True)
        jax_returns = _jax_replay(copy, settings)
        path = export.export(copy, "onnx")[0]
        played = deploy_run.main([path, "--episodes", str(episodes)])
    diff, vs_jax = np.abs(again["returns"] - cached["returns"]), np.abs(again["returns"] - jax_returns)
    return {"run_dir": run_dir, "settings": {k: v for k, v in settings.items() if k != "run"},
            "artifact": again["artifact"], "cached_returns": cached["returns"].tolist(),
            "exported_returns": again["returns"].tolist(), "max_abs_return_diff": float(diff.max()),
            "max_rel_return_diff": float((diff / np.abs(cached["returns"])).max()),
            "lengths_equal": bool(np.array_equal(again["lengths"], cached["lengths"])),
            "jax_returns_here": jax_returns.tolist(), "max_abs_return_diff_vs_jax_here": float(vs_jax.max()),
            "cached_mean_return": float(cached["returns"].mean()),
            "exported_mean_return": float(again["returns"].mean()),
            "jax_mean_return_here": float(jax_returns.mean()),
            "runner": {k: played[k] for k in ("env", "episodes", "seed", "returns", "lengths", "mean_return")}}


def _jax_replay(run_dir: str, settings: dict[str, Any]) -> np.ndarray:
    """Returns `[S, G]` of the same episodes played here by the JAX policy (`gym_eval`, as the cache was made)."""
    import jax

    from jaxrl_cc.evaluation import gym_eval
    from jaxrl_cc.runs import policy_io
    from jaxrl_cc.study import evaluation

    _, config, env, actor_params = policy_io.load_actor_params(run_dir)
    start = evaluation.gym_initial_states(env, settings["num_episodes"], settings["seed"], settings["eval_episodes"])
    policy = jax.tree_util.Partial(policy_io.deterministic_act, config)
    n = jax.tree.leaves(actor_params)[0].shape[0]
    return np.stack([gym_eval.evaluate_on_gymnasium(
        policy, jax.tree.map(lambda x: np.asarray(x[p]), actor_params), settings["num_episodes"], settings["seed"],
        settings["num_steps"], initial_states=start, env_id=settings["env"]).returns for p in range(n)])


def main(args: Args, argv: list[str] | None = None) -> dict[str, Any]:
    """`check_run` of every run folder, with the command and the packages; printed, and written to `--out`."""
    from jaxrl_cc.runs import provenance

    runs = [check_run(d, args.episodes) for d in args.run_dirs]
    out = {"what": __doc__.splitlines()[0], **provenance.record(None if argv is None else [sys.argv[0], *argv]),
           "simulator": "gymnasium", "physics": "Gymnasium's MuJoCo (C engine, float64); policies on the CPU, float32",
           "runs": runs}
    out["packages"].update({k: export.package_version(k) for k in ("jax2onnx", "onnxruntime", "gymnasium")})
    for r in out["runs"]:
        print(f"{r['run_dir']}: cached {r['cached_mean_return']:.1f}, JAX here {r['jax_mean_return_here']:.1f}, "
              f"exported ({r['artifact']}) "
              f"{r['exported_mean_return']:.1f}, max |diff| {r['max_abs_return_diff']:.3g}, lengths equal "
              f"{r['lengths_equal']}; runner {r['runner']['mean_return']:.1f} over {r['runner']['episodes']} episodes")
    write_json(args.out, out)
    return out
