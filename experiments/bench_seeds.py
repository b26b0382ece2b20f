"""Seeds per GPU: how compile time, throughput and memory scale with the number of vmapped seeds.

    python experiments/bench_seeds.py --algos sac ppo --num-seeds 1 2 4 8 16 32 64 128

See `jaxrl_cc.bench.seeds` for what is measured.
"""

import sys

from jaxrl_cc import cli
from jaxrl_cc.bench import seeds

if __name__ == "__main__":
    sys.exit(cli.script(seeds.Args, seeds.main))
