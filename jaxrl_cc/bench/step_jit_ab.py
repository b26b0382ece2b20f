"""A/B of `Walker2d.step`'s per-instance `jax.jit` (commit 51d7866) against the step before it.

    python experiments/ab_step_jit.py --batch 4096 --steps 100              # runs/bench/step_jit_ab-TIMESTAMP.json
    python -m jaxrl_cc.bench step_jit_ab --batch 4096 --steps 100 --commit  # benchmarks/step_jit_ab.json

Before 51d7866, `step` traced its body inline into every program that called it; since then it calls
one `jax.jit` per instance, which traces MJX's step once per input signature (much less CPU tracing
time) and which XLA inlines into the enclosing program. This checks that the compiled program is
no slower: both forms step `batch` envs for `steps` steps in one `lax.scan` (`common.env_program`,
random actions drawn inside), are compiled one after the other (`common.compile_all`), then timed
alternately, `repeats` calls each. It reports every call's seconds, env steps per second at the
median, the ratio of median times jit/inline, and whether the final observations are bitwise equal.
"""

from __future__ import annotations

import json
import platform
import sys
import time
from dataclasses import dataclass

import jax
import numpy as np

from jaxrl_cc.runs import checkpoint
from jaxrl_cc.bench.common import Output, compile_all, env_program, write_json
from jaxrl_cc.envs.walker2d import DEFAULT_PHYSICS_PRECISION, Walker2d


class InlineStepWalker2d(Walker2d):
    """`Walker2d` with the step of commit 4557055: the body traced inline, no per-instance jit."""

    def step(self, state, action):
        return self._step(state, self.check_action(action))


@dataclass
class Args(Output):
    batch: int = 4096
    """environments stepped in parallel"""
    steps: int = 100
    """env steps per timed call, in one lax.scan"""
    repeats: int = 7
    """timed calls of each form, alternating"""

    COMMITTED = "benchmarks/step_jit_ab.json"
    KINDS = {"batch": "count", "steps": "count", "repeats": "count"}


def main(args: Args) -> dict:
    key = jax.random.PRNGKey(0)
    res = {"command": "python " + " ".join(sys.argv), "device": jax.devices()[0].device_kind,
           "platform": platform.platform(), "physics_precision": DEFAULT_PHYSICS_PRECISION, "versions": checkpoint.package_versions(),
           "batch": args.batch, "steps": args.steps}
    envs = {"inline": InlineStepWalker2d(), "jit": Walker2d()}
    states = {n: jax.jit(jax.vmap(env.reset))(jax.random.split(key, args.batch)) for n, env in envs.items()}
    compiled = compile_all({n: (env_program(env, args.steps, env.action_size), (states[n], key)) for n, env in envs.items()},
                           workers=1)
    exes = {n: exe for n, (exe, _) in compiled.items()}
    res.update({f"compile_s_{n}": compile_s for n, (_, compile_s) in compiled.items()})
    outs = {n: np.asarray(jax.block_until_ready(exes[n](states[n], key))) for n in exes}
    res["bitwise_equal"] = bool(np.array_equal(outs["inline"], outs["jit"]))
    times = {n: [] for n in exes}
    for i in range(args.repeats):
        for n in ("inline", "jit") if i % 2 == 0 else ("jit", "inline"):
            t0 = time.perf_counter()
            jax.block_until_ready(exes[n](states[n], key))
            times[n].append(time.perf_counter() - t0)
    for n, ts in times.items():
        res[f"run_s_{n}"] = ts
        res[f"env_steps_per_s_{n}"] = args.batch * args.steps / float(np.median(ts))
    res["time_ratio_jit_over_inline"] = float(np.median(times["jit"]) / np.median(times["inline"]))
    write_json(args.out, res)
    print(json.dumps(res, indent=1))
    return res
