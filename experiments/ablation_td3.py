"""TD3's three fixes, one at a time, on MJX Walker2d-v5: TD3, TD3 without each fix, and DDPG.

    python experiments/ablation_td3.py --num-seeds 5 --budget-s 90 --commit   # benchmarks/td3_ablation.{json,md,png}
    python experiments/ablation_td3.py --num-seeds 5 --total-env-steps 500000 --parallel   # one GPU, 5 processes
    python experiments/ablation_td3.py --merge A.json B.json --commit

See `jaxrl_cc.bench.ablation` for the variants and what is written.
"""

import sys

from jaxrl_cc import cli
from jaxrl_cc.bench import ablation

if __name__ == "__main__":
    sys.exit(cli.script(ablation.Args, ablation.main))
