"""One-step error of Walker2d against Gymnasium for several solver caps (CPU).

    python experiments/solver_conformance.py

See `jaxrl_cc.bench.solver_conformance`.
"""

import sys

from jaxrl_cc import cli
from jaxrl_cc.bench import solver_conformance

if __name__ == "__main__":
    sys.exit(cli.script(solver_conformance.Args, solver_conformance.main))
