"""Turn what a `gpu_stages.sh train_*` command handed back into a committed benchmark record.

    python experiments/collect_train.py --files DIR --algo sac --dest sac_walker2d_8min_h200 \
        --command "OUT=$OUT bash experiments/gpu_stages.sh train_sac" --device-note "kind nvidia-h200, 2026-12-16"

See `jaxrl_cc.bench.collect_train` for what is written.
"""

import sys

from jaxrl_cc import cli
from jaxrl_cc.bench import collect_train

if __name__ == "__main__":
    sys.exit(cli.script(collect_train.Args, collect_train.main))
