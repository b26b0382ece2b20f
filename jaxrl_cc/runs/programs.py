"""Plan -> Programs: the vmapped init / warm-up / chunk / evaluation programs of a plan, compiled.

`compile_programs(plan)` traces them (a resumed run's checkpoint is checked against the state's
shapes first) and compiles the chunk and evaluation programs, in two threads on an accelerator.
"""

from __future__ import annotations

from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from typing import Any

import jax
import jax.numpy as jnp

from jaxrl_cc.common import fault
from jaxrl_cc.runs import folder as runs, ownership
from jaxrl_cc.runs import checkpoint as ckpt
from jaxrl_cc.training.train import make_train, state_axes
from jaxrl_cc.training.train_onpolicy import make_train as make_train_onpolicy
from jaxrl_cc.runs.plan import Plan


@dataclass
class Programs:
    """The compiled, vmapped programs of a plan (and the host-side trace counts)."""

    init: Callable
    warmup: Callable
    chunk: Any  # compiled: (ts, configs, eval keys [programs, 2]) -> (ts, metrics)
    evaluate: Any  # compiled: (ts, keys [programs, 2], configs) -> EvalResult
    state_sharding: Any
    traces: dict[str, int]


def _jitted(plan: Plan) -> tuple[Callable, Callable, Callable, Callable, Any, dict[str, int]]:
    """init `(keys, configs)`, warm-up `(ts, configs)`, chunk `(ts, configs, eval_keys)` and evaluation
    `(ts, eval_keys, configs)`, vmapped over the programs and jitted with the plan's placement; the
    chunk's `eval_keys` [programs, 2] begin its cohort of in-loop evaluation episodes (unused without)."""
    tc, cfg_axis, placement = plan.tc, plan.cfg_axis, plan.placement
    tr = (make_train_onpolicy if plan.on_policy else make_train)(plan.module, plan.env, plan.randomization)
    key = jax.ShapeDtypeStruct(plan.keys.shape[1:], plan.keys.dtype)  # one program's (shape only: no shard read)
    ts_axes = state_axes(jax.eval_shape(lambda k, c: tr.init(k, c, tc), key, plan.config))
    ts_sh, batch_sh, jit = placement.state(ts_axes), placement.batch, placement.jit
    traces = {"chunk": 0, "eval": 0}  # Python side effects run once per trace

    def chunk_body(ts, c, k):
        traces["chunk"] += 1
        return tr.run_chunk(ts, c, tc, tc.iters_per_eval, k if tc.eval_in_loop else None)

    def eval_body(ts, k, c):
        traces["eval"] += 1
        return tr.evaluate(ts, k, c, tc)

    # vmap over programs; the shared update counter stays unbatched (see state_axes)
    chunk = jax.vmap(chunk_body, in_axes=(ts_axes, cfg_axis, 0), out_axes=(ts_axes, 0))
    init = jit(jax.vmap(lambda k, c: tr.init(k, c, tc), in_axes=(0, cfg_axis), out_axes=ts_axes), ts_sh)
    warm = jit(jax.vmap(lambda ts, c: tr.warmup(ts, c, tc), in_axes=(ts_axes, cfg_axis), out_axes=ts_axes),
               ts_sh, donate_argnums=0)
    return (init, warm, jit(chunk, (ts_sh, batch_sh), donate_argnums=0),
            jit(jax.vmap(eval_body, in_axes=(ts_axes, 0, cfg_axis)), batch_sh), ts_sh, traces)


def compile_programs(plan: Plan) -> tuple[Programs, Any, list]:
    """The programs of `plan`, its initial state, and the chunk and evaluation compiling.

    The chunk and evaluation programs are traced here; on an accelerator they compile in two threads
    (XLA compiles outside the GIL) while the caller runs the warm-up; on the CPU the host's cores
    also run the programs, and overlapping only slows everything (measured on 2 cores), so they are
    compiled before returning. `finish_compiling` fills them in.
    """
    init, warm, chunk_fn, eval_fn, ts_sh, traces = _jitted(plan)
    if plan.restores:  # a checkpoint of another state fails here, naming the leaf, before any compile
        target = {"ts": jax.eval_shape(init, plan.keys, plan.configs), "eval_key": jax.ShapeDtypeStruct((2,), jnp.uint32)}
        ckpt_dir = runs.path(plan.run_dir, runs.CHECKPOINT)
        ckpt.check(ckpt_dir, target)
        ownership.check_owner(plan.run_dir, plan.resolved, ckpt.load_meta(ckpt_dir))
    ts = init(plan.keys, plan.configs)
    lowered = (chunk_fn.lower(ts, plan.configs, plan.keys), eval_fn.lower(ts, plan.keys, plan.configs))
    fault.point("compile")
    on_cpu = jax.default_backend() == "cpu"
    pool = ThreadPoolExecutor(max_workers=1 if on_cpu else 2)
    pending = [pool.submit(low.compile) for low in lowered]
    pool.shutdown(wait=on_cpu)
    return Programs(init, warm, None, None, ts_sh, traces), ts, pending


def finish_compiling(programs: Programs, pending: list) -> Programs:
    programs.chunk, programs.evaluate = (f.result() for f in pending)
    return programs
