"""Soak run: one long training run at a large batch and buffer, watching memory and throughput.

    python experiments/soak.py --budget-s 540 --num-seeds 8 --num-envs 1024 --batch-size 4096 \
        --buffer-size 20000000 --out /tmp/soak_h100.json               # one GPU, 540 s of training
    python experiments/soak.py --resume --budget-s 400 --out /tmp/soak_h100_part2.json       # then more

See `jaxrl_cc.bench.soak` for what is recorded.
"""

import sys

from jaxrl_cc import cli
from jaxrl_cc.bench import soak

if __name__ == "__main__":
    sys.exit(cli.script(soak.Args, soak.main))
