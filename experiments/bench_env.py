"""Throughput of the batched MJX Walker2d-v5 against a bare `mjx.step` loop, and solver trade-offs.

    python experiments/bench_env.py             # runs/bench/env_throughput-TIMESTAMP.json (--commit: benchmarks/env_throughput.json)

See `jaxrl_cc.bench.env_throughput` for what is measured.
"""

import sys

from jaxrl_cc import cli
from jaxrl_cc.bench import env_throughput

if __name__ == "__main__":
    sys.exit(cli.script(env_throughput.Args, env_throughput.main))
