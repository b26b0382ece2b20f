"""Scaling of the sharded seed sweep over the GPUs of one host, against the one-GPU baseline.

    python experiments/bench_multi_gpu.py --num-seeds 16 --commit   # D = 1, 2, 4, 8 (<= host): benchmarks/multi_gpu.json

See `jaxrl_cc.bench.multi_gpu` for what is measured.
"""

import sys

from jaxrl_cc import cli
from jaxrl_cc.bench import multi_gpu

if __name__ == "__main__":
    sys.exit(cli.script(multi_gpu.Args, multi_gpu.main))
