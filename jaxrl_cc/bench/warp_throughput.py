"""MJX's two physics implementations on one card: JAX (`impl="jax"`) against MuJoCo Warp (`impl="warp"`).

    python -m jaxrl_cc.bench warp_throughput --batches 1024 4096 16384 65536 --commit  # benchmarks/warp_throughput.json
    python -m jaxrl_cc.bench warp_throughput --env ant --batches 1024 4096 16384 --out runs/bench/warp_ant.json

For each batch size B and implementation, `B` worlds of the task's own MJX model on that implementation
(`--env`, Walker2d-v5's by default, with its solver settings; Ant's and Humanoid's Warp model computes the
contact forces in every step, as their envs do) step `--steps` physics steps in one `lax.scan` of
`vmap(mjx.step)` under `jit` (under vmap the batch becomes Warp's worlds), with actions drawn
uniformly in the control range. Reported: physics steps/s over all worlds (one `mjx.step` each),
env steps/s (an env step is `frame_skip` of them; the env's observation and reward are not timed),
the compile seconds, and the ratio warp / jax. The JAX implementation runs its matrix products at
`physics_precision` (default `highest`, the envs' default; `default` is TF32 on tensor-core GPUs).
`agreement` is the largest |qpos| difference between the two implementations after 1 and 100 steps from
the same states under the same actions (both float32; chaotic contact dynamics grow differences over steps).

Warp needs `warp-lang` (mujoco-mjx's `[warp]` extra); it runs on an NVIDIA GPU, and on the CPU (a check of
the CLI).
"""

from __future__ import annotations

import functools
import time
from dataclasses import dataclass, field

import jax
import jax.numpy as jnp
import numpy as np

from jaxrl_cc.runs import provenance
from jaxrl_cc.envs._mjx import mjx
from jaxrl_cc.bench.common import Output, failure, median_time, raise_failures, write_json


@dataclass
class Args(Output):
    env: str = "walker2d"
    batches: list[int] = field(default_factory=lambda: [1024, 4096, 16384, 65536])
    steps: int = 200
    """physics steps per timed call"""
    impls: list[str] = field(default_factory=lambda: ["jax", "warp"])
    physics_precision: str = "highest"
    naconmax_per_world: int = 8
    """contacts allocated per world (Warp allocates `naconmax` across all worlds)"""
    njmax: int = 64
    """constraint rows allocated per world (Warp)"""
    repeats: int = 3

    COMMITTED = "benchmarks/warp_throughput.json"
    KINDS = {"batches": "count", "steps": "count", "naconmax_per_world": "count", "njmax": "count", "repeats": "count"}

    def check(self) -> None:
        """The implementations are some of jax, warp; the precision one of the env's."""
        from jaxrl_cc.envs.gym_mujoco import PHYSICS_PRECISIONS

        if not self.impls or any(i not in ("jax", "warp") for i in self.impls):
            raise ValueError(f"impls={self.impls!r} is invalid; allowed: some of jax, warp")
        if self.physics_precision not in PHYSICS_PRECISIONS:
            raise ValueError(f"physics_precision={self.physics_precision!r} is invalid; allowed: "
                             f"{', '.join(PHYSICS_PRECISIONS)}")


def _init(mj_model, impl: str, batch: int, args: Args):
    kw = {} if impl == "jax" else {"naconmax": args.naconmax_per_world * batch, "njmax": args.njmax}
    qpos0 = jnp.asarray(mj_model.qpos0, jnp.float32)

    @jax.vmap
    def init(key):
        d = mjx.make_data(mj_model, impl=impl, **kw)
        return d.replace(qpos=qpos0 + 0.005 * jax.random.uniform(key, qpos0.shape, minval=-1, maxval=1))

    return jax.jit(init)(jax.random.split(jax.random.PRNGKey(0), batch))


def _rollout(model, ctrl_range, steps: int, precision: str, trajectory: bool = False):
    """`run(d [B], key)`: `steps` batched physics steps under uniform random controls in one `lax.scan`; the final
    data, or with `trajectory` the qpos after every step `[steps, B, nq]`."""
    lo, hi = jnp.asarray(ctrl_range[:, 0]), jnp.asarray(ctrl_range[:, 1])

    def run(d, key):
        def body(d, k):
            ctrl = jax.random.uniform(k, d.ctrl.shape, minval=lo, maxval=hi)
            with jax.default_matmul_precision(precision):
                d = jax.vmap(mjx.step, in_axes=(None, 0))(model, d.replace(ctrl=ctrl))
            return d, (d.qpos if trajectory else None)

        d, qpos = jax.lax.scan(body, d, jax.random.split(key, steps))
        return qpos if trajectory else d

    return functools.partial(jax.jit, compiler_options={"xla_gpu_graph_min_graph_size": 1})(run)


def measure(mj_model, impl: str, batch: int, args: Args) -> tuple[dict, np.ndarray]:
    """{steps_per_s, env_steps_per_s, compile_s} of one implementation at one batch, and qpos after 1 and 100
    steps [2, B, nq]."""
    from jaxrl_cc.envs import make_env

    env = make_env(args.env, impl=impl)
    model = env.model  # the env's own: on Warp with its contact-force pass where the task reads them
    d = _init(mj_model, impl, batch, args)
    ctrl_range = np.asarray(mj_model.actuator_ctrlrange, np.float32)
    key = jax.random.PRNGKey(1)
    t0 = time.perf_counter()
    exe = _rollout(model, ctrl_range, args.steps, args.physics_precision).lower(d, key).compile()
    compile_s = time.perf_counter() - t0
    call_s = median_time(exe, d, key, repeats=args.repeats)
    qpos = np.asarray(_rollout(model, ctrl_range, 100, args.physics_precision, trajectory=True)(d, key))[[0, 99]]
    return {"steps_per_s": batch * args.steps / call_s,
            "env_steps_per_s": batch * args.steps / call_s / env.frame_skip, "compile_s": round(compile_s, 2),
            "median_call_s": round(call_s, 4)}, qpos


def main(args: Args) -> dict:
    from jaxrl_cc.runs import checkpoint
    from jaxrl_cc.envs import make_env

    env = make_env(args.env, impl="jax")
    mj_model = env.mj_model
    record = {**provenance.record(), "device": checkpoint.device_label(), "env": args.env,
              "physics_precision": args.physics_precision, "frame_skip": env.frame_skip,
              "integrator": int(mj_model.opt.integrator), "solver_iterations": int(mj_model.opt.iterations),
              "ls_iterations": int(mj_model.opt.ls_iterations), "steps_per_call": args.steps, "rows": []}
    failures = []
    for batch in args.batches:
        row, qpos = {"batch": batch}, {}
        for impl in args.impls:
            try:
                row[impl], qpos[impl] = measure(mj_model, impl, batch, args)
            except Exception as err:  # recorded, and the next measurement goes on (e.g. Warp out of memory)
                row[impl] = {"error": failure(err)}
                failures.append(f"{impl} at batch {batch}: {row[impl]['error']}")
        if all("steps_per_s" in row.get(i, {}) for i in ("jax", "warp")):
            row["warp_over_jax"] = round(row["warp"]["steps_per_s"] / row["jax"]["steps_per_s"], 3)
            diff = np.abs(qpos["warp"] - qpos["jax"]).max(axis=(1, 2))
            row["agreement"] = {"max_abs_qpos_after_1": float(diff[0]), "max_abs_qpos_after_100": float(diff[1])}
        record["rows"].append(row)
        print(row, flush=True)
        write_json(args.out, record)
    raise_failures(args.out, failures)
    return record
