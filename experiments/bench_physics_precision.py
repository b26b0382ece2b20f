"""Walker2d's physics at each `physics_precision`: error against Gymnasium and env steps/s, on one device.

    python experiments/bench_physics_precision.py --out /tmp/physics_precision_h100.json   # --commit: benchmarks/physics_precision.json

See `jaxrl_cc.bench.physics_precision` for what is measured.
"""

import sys

from jaxrl_cc import cli
from jaxrl_cc.bench import physics_precision

if __name__ == "__main__":
    sys.exit(cli.script(physics_precision.Args, physics_precision.run))
