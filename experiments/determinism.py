"""Run-to-run determinism on the device: same seed, same bits? And what XLA's deterministic mode costs.

    python experiments/determinism.py --commit                                 # GPU: 4 short SAC runs, benchmarks/determinism.json
    python experiments/determinism.py --preset cheap --out /tmp/det.json        # CPU smoke run (PointMass)

See `jaxrl_cc.bench.determinism` for what is compared.
"""

import sys

from jaxrl_cc import cli
from jaxrl_cc.bench import determinism

if __name__ == "__main__":
    sys.exit(cli.run(lambda argv: cli.guarded(determinism.cli, cli.parse(determinism.Args, argv), argv), sys.argv[1:]))
