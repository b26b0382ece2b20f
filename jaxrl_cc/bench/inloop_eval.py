"""What evaluation costs: a training chunk with and without the in-loop evaluation rows, and the
separate evaluation that stops training, in one process on one device.

    python -m jaxrl_cc.bench inloop_eval --algos sac ppo --num-seeds 5 --iters 100 --commit  # benchmarks/inloop_eval.json

For each algorithm (the `--preset`'s configs, `--num-seeds` vmapped seeds, as `experiments/run.py`
trains them): the chunk program of `--iters` iterations compiled twice, `eval_in_loop` off and on
(`jaxrl_cc.training.inloop_eval`), each timed over `--repeats` calls after one untimed call; and the
separate evaluation program (the one a run without in-loop evaluation calls after every chunk:
`num_eval_episodes` episodes of up to `eval_steps` steps per seed). Reported: seconds per
iteration of both chunks, `inloop_overhead` = (with rows - without) / without, and what the
separate evaluation adds to one evaluation period of the preset (`iters_per_eval` iterations).

With `--runner-periods N` (and `--no-micro` to skip the above), the whole runner instead, as a
user runs it: `--runner-periods` evaluation periods of the preset trained twice, evaluating after
each chunk and in the loop (`RunSpec.eval_in_loop`), each after its own compile. `train_s` of the
first run is the chunks alone; `evaluation_cost` = (wall-clock after compiling, with the in-loop
run's final separate evaluation) / that - 1, for both.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import jax

from jaxrl_cc.runs import provenance
from jaxrl_cc.training import train, train_onpolicy
from jaxrl_cc.bench.common import Output, check_algos, median_time, write_json


@dataclass
class Args(Output):
    algos: list[str] = field(default_factory=lambda: ["sac", "ppo"])
    preset: str = "default"
    num_seeds: int = 5
    iters: int = 100
    """iterations of the timed chunk programs (off-policy: env steps + updates; on-policy: rollouts)"""
    repeats: int = 2
    micro: bool = True
    """time the chunk programs with and without the rows, and the separate evaluation"""
    runner_periods: int = 0
    """train this many evaluation periods through the runner, evaluating after each chunk and in the loop"""

    COMMITTED = "benchmarks/inloop_eval.json"
    KINDS = {"num_seeds": "count", "iters": "count", "repeats": "count", "runner_periods": "index"}

    def check(self) -> None:
        """Known algorithms (an unknown name fails before anything compiles), and something to measure."""
        check_algos(self.algos)
        if not self.micro and self.runner_periods == 0:
            raise ValueError("--no-micro with runner_periods=0 is invalid: nothing to measure; allowed: "
                             "--runner-periods N (N >= 1), or --micro")


def measure(algo: str, args: Args) -> dict:
    from jaxrl_cc.runs import runner
    from jaxrl_cc.runs.spec import RunSpec

    plan = runner.resolve(RunSpec(algo=algo, preset=args.preset, num_seeds=args.num_seeds, quiet=True,
                                  checkpoint=False).validate())
    make = train_onpolicy.make_train if plan.on_policy else train.make_train
    tr, config, keys = make(plan.module, plan.env), plan.config, plan.keys
    out = {"iters": args.iters, "iters_per_eval": plan.tc.iters_per_eval}
    for name, tc in (("plain", plan.tc.replace(eval_in_loop=False)), ("inloop", plan.tc.replace(eval_in_loop=True))):
        axes = train.state_axes(jax.eval_shape(lambda k, tc=tc: tr.init(k, config, tc), keys[0]))
        init = jax.jit(jax.vmap(lambda k, tc=tc: tr.warmup(tr.init(k, config, tc), config, tc), out_axes=axes))
        chunk = jax.jit(jax.vmap(lambda ts, k, tc=tc: tr.run_chunk(ts, config, tc, args.iters, k), in_axes=(axes, 0),
                                 out_axes=(axes, 0)))
        ts = jax.block_until_ready(init(keys))
        t0 = time.perf_counter()
        compiled = chunk.lower(ts, keys).compile()
        out[f"{name}_compile_s"] = round(time.perf_counter() - t0, 2)
        out[f"{name}_s_per_iter"] = median_time(compiled, ts, keys, repeats=args.repeats) / args.iters
        if name == "inloop":
            out["eval_cohorts"] = tc.eval_cohorts
        else:
            evaluate = jax.jit(jax.vmap(lambda ts, k, tc=tc: tr.evaluate(ts, k, config, tc), in_axes=(axes, 0)))
            out["separate_eval_s"] = median_time(evaluate, ts, keys, repeats=args.repeats)
    period = plan.tc.iters_per_eval * out["plain_s_per_iter"]
    out["inloop_overhead"] = out["inloop_s_per_iter"] / out["plain_s_per_iter"] - 1.0
    out["separate_eval_share_of_period"] = out["separate_eval_s"] / (period + out["separate_eval_s"])
    return out


def runner_runs(algo: str, args: Args) -> dict:
    """`args.runner_periods` periods through `runner.train`, with the separate and the in-loop evaluation."""
    import tempfile

    from jaxrl_cc.runs import runner
    from jaxrl_cc.runs.spec import RunSpec

    spec = RunSpec(algo=algo, preset=args.preset, num_seeds=args.num_seeds, quiet=True, checkpoint=False)
    sched = runner.resolve(spec.validate()).schedule
    total = sched["warmup_env_steps"] + args.runner_periods * sched["eval_period_env_steps"]
    out: dict = {"periods": args.runner_periods, "total_env_steps": total}
    with tempfile.TemporaryDirectory(prefix="jaxrl_cc_inloop_") as tmp:
        for name, in_loop in (("separate", False), ("inloop", True)):
            s = runner.train(RunSpec(**{**spec.__dict__, "total_env_steps": total, "eval_in_loop": in_loop,
                                        "run_dir": f"{tmp}/{name}"}).validate())
            out[name] = {k: s[k] for k in ("compile_and_warmup_s", "train_s", "wall_s_after_compile", "curve_env_steps",
                                           "curve_eval_return", "curve_wall_s", "final_eval_return_mean",
                                           "env_steps_per_s_total", "compile_cache", "final_evaluation_s")}
    chunks_s = out["separate"]["train_s"]  # the training chunks alone
    for name in ("separate", "inloop"):
        wall = out[name]["wall_s_after_compile"] + out[name]["final_evaluation_s"]
        out[name]["evaluation_cost"] = wall / chunks_s - 1.0
    return out


def main(args: Args) -> dict:
    record = {**provenance.record(), "preset": args.preset, "num_seeds": args.num_seeds, "algos": {}}
    for algo in args.algos:
        record["algos"][algo] = {}
        if args.micro:
            record["algos"][algo] = measure(algo, args)
            write_json(args.out, record)
        if args.runner_periods > 0:
            record["algos"][algo]["runner"] = runner_runs(algo, args)
            write_json(args.out, record)
    return record
