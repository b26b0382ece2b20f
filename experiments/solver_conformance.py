"""One-step error of Walker2d against Gymnasium for several solver caps (CPU).

    python experiments/solver_conformance.py

See `jaxrl_cc.bench.solver_conformance`.
"""

import tyro

from jaxrl_cc.bench import solver_conformance

if __name__ == "__main__":
    solver_conformance.main(tyro.cli(solver_conformance.Args))
