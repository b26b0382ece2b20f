"""Every benchmark by name: `python -m jaxrl_cc.bench NAME [ARGS...]`.

    python -m jaxrl_cc.bench                          # the names
    python -m jaxrl_cc.bench env_throughput --help    # as `python experiments/bench_env.py --help`
    python -m jaxrl_cc.bench seeds --algos sac ppo

`BENCHMARKS` maps a name to (module of `jaxrl_cc.bench`, its options dataclass, its main function);
the module is imported only when its name is run. A main function that takes `argv` gets the
benchmark's arguments too (those that start child processes pass them on); a benchmark without
an options dataclass (None) parses its arguments itself.
"""

from __future__ import annotations

import importlib
import inspect
import sys

BENCHMARKS: dict[str, tuple[str, str | None, str]] = {
    "env_throughput": ("env_throughput", "Args", "main"),        # experiments/bench_env.py
    "seeds": ("seeds", "Args", "main"),                          # experiments/bench_seeds.py
    "multi_gpu": ("multi_gpu", "Args", "main"),                  # experiments/bench_multi_gpu.py
    "determinism": ("determinism", "Args", "cli"),               # experiments/determinism.py
    "soak": ("soak", "Args", "main"),                            # experiments/soak.py
    "step_jit_ab": ("step_jit_ab", "Args", "main"),              # experiments/ab_step_jit.py
    "vs_brax": ("vs_brax", "Args", "main"),                      # experiments/bench_vs_brax.py
    "ablation": ("ablation", "Args", "main"),                    # experiments/ablation_td3.py
    "collect_train": ("collect_train", "Args", "main"),          # experiments/collect_train.py
    "policy_health": ("policy_health", "Args", "main"),          # experiments/policy_health.py
    "solver_conformance": ("solver_conformance", "Args", "main"),  # experiments/solver_conformance.py
    "gym_reference": ("gym_reference", "Args", "main"),          # experiments/make_gym_reference.py
    "physics_precision": ("physics_precision", "Args", "run"),   # experiments/bench_physics_precision.py
    "compile_time": ("compile_time", "Args", "main"),
    "inloop_eval": ("inloop_eval", "Args", "main"),
    "to_goal": ("to_goal", "Args", "main"),
    "random_scores": ("random_scores", "Args", "main"),
    "warp_throughput": ("warp_throughput", "Args", "main"),
}


def run(argv: list[str]) -> object:
    """Run benchmark `argv[0]` with the arguments `argv[1:]`; its main function's result."""
    name, rest = argv[0], argv[1:]
    module_name, args_name, main_name = BENCHMARKS[name]
    module = importlib.import_module(f"jaxrl_cc.bench.{module_name}")
    main = getattr(module, main_name)
    prog = f"python -m jaxrl_cc.bench {name}"
    sys.argv = [f"-m jaxrl_cc.bench {name}", *rest]  # the records' command: `python -m jaxrl_cc.bench NAME ...`
    if args_name is None:
        return main(rest, prog=prog)
    from jaxrl_cc import cli

    args = cli.parse(getattr(module, args_name), rest, prog=prog)  # checked (Output.validate) before it runs
    return main(args, rest) if "argv" in inspect.signature(main).parameters else main(args)


if __name__ == "__main__":
    if len(sys.argv) < 2 or sys.argv[1] not in BENCHMARKS:
        bad = sys.argv[1] if len(sys.argv) > 1 else None
        if bad not in (None, "-h", "--help"):
            print(f"error: unknown benchmark {bad!r}; one of: {', '.join(BENCHMARKS)}", file=sys.stderr)
            sys.exit(2)
        print(__doc__.split("\n\n")[0] + "\n\nbenchmarks: " + ", ".join(BENCHMARKS))
        sys.exit(0)
    from jaxrl_cc import cli

    sys.exit(cli.run(run, sys.argv[1:]))
