"""Every benchmark by name: `python -m jaxrl_cc.bench NAME [ARGS...]`.

    python -m jaxrl_cc.bench                          # the names
    python -m jaxrl_cc.bench env_throughput --help    # as `python experiments/bench_env.py --help`
    python -m jaxrl_cc.bench seeds --algos sac ppo
    python -m jaxrl_cc.bench stages                   # the GPU stages (jaxrl_cc.bench.stages): not a benchmark

`BENCHMARKS` maps a name to (module of `jaxrl_cc.bench`, its options dataclass, its main function);
the module is imported only when its name is run. The options are parsed and checked by
`jaxrl_cc.cli.parse` (bad input: one line, exit status 2, before anything compiles). A main function
that takes `argv` gets the benchmark's arguments too (those that start child processes pass them on).
"""

from __future__ import annotations

import importlib
import inspect
import sys

# the benchmarks by name; each is the module of that name (its options dataclass `Args`, its function `main`,
# or the function MAIN names). Their scripts: experiments/bench_env.py (env_throughput), bench_seeds.py,
# bench_multi_gpu.py, determinism.py, soak.py, ab_step_jit.py, bench_vs_brax.py, ablation_td3.py,
# collect_train.py, policy_health.py, solver_conformance.py, make_gym_reference.py, bench_physics_precision.py
NAMES = ("env_throughput", "seeds", "multi_gpu", "determinism", "soak", "step_jit_ab", "vs_brax", "ablation",
         "collect_train", "policy_health", "solver_conformance", "gym_reference", "physics_precision", "compile_time",
         "inloop_eval", "to_goal", "random_scores", "warp_throughput", "deploy_check")
MAIN = {"determinism": "cli", "physics_precision": "run"}
BENCHMARKS: dict[str, tuple[str, str, str]] = {n: (n, "Args", MAIN.get(n, "main")) for n in NAMES}


def run(argv: list[str]) -> object:
    """Run benchmark `argv[0]` with the arguments `argv[1:]`; its main function's result."""
    name, rest = argv[0], argv[1:]
    module_name, args_name, main_name = BENCHMARKS[name]
    module = importlib.import_module(f"jaxrl_cc.bench.{module_name}")
    main = getattr(module, main_name)
    prog = f"python -m jaxrl_cc.bench {name}"
    sys.argv = [f"-m jaxrl_cc.bench {name}", *rest]  # the records' command: `python -m jaxrl_cc.bench NAME ...`
    from jaxrl_cc import cli

    args = cli.parse(getattr(module, args_name), rest, prog=prog)  # checked (Output.validate) before it runs
    return cli.guarded(main, args, rest) if "argv" in inspect.signature(main).parameters else cli.guarded(main, args)


if __name__ == "__main__":
    if sys.argv[1:2] == ["stages"]:  # a listing of the GPU stages' registry, no record written
        from jaxrl_cc.bench import stages

        if sys.argv[2:]:
            print(f"error: stages takes no arguments, got {' '.join(sys.argv[2:])!r}; allowed: "
                  "python -m jaxrl_cc.bench stages", file=sys.stderr)
            sys.exit(2)
        print(stages.listing())
        sys.exit(0)
    if len(sys.argv) < 2 or sys.argv[1] not in BENCHMARKS:
        bad = sys.argv[1] if len(sys.argv) > 1 else None
        if bad not in (None, "-h", "--help"):
            print(f"error: unknown benchmark {bad!r}; one of: {', '.join(BENCHMARKS)}", file=sys.stderr)
            sys.exit(2)
        print(__doc__.split("\n\n")[0] + "\n\nbenchmarks: " + ", ".join(BENCHMARKS) + "\nand: stages (the GPU stages)")
        sys.exit(0)
    from jaxrl_cc import cli

    sys.exit(cli.run(run, sys.argv[1:]))
