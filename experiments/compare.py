"""The comparative study of the seed paper: TD3, SAC, PPO (and DDPG/A2C) on MJX Walker2d-v5, one command.

    python experiments/compare.py                                   # GPU: 5 seeds each, default presets
    python experiments/compare.py --budget-s 100 --out benchmarks/compare
    python experiments/compare.py --quick                           # PointMass, tiny budgets: CPU minutes
    python experiments/compare.py --runs runs/td3-x runs/sac-y       # evaluate finished runs, no training
    python experiments/compare.py --sweep lr                        # 5 learning rates around each default
    python experiments/compare.py --quick --sweep lr                # 3 values, PointMass, CPU minutes
    python experiments/compare.py --sweep actor_lr=1e-4,3e-4,1e-3   # one field (algorithms without it skipped)
    python experiments/compare.py --randomize strong                # + each algorithm with domain randomization

Train (RUN_ROOT/ALGO; reused when finished, resumed when interrupted), evaluate under the
perturbation grid and in Gymnasium, and write the report (OUT/report.md, report.json, figures).
The study lives in `jaxrl_cc.study` (its package docstring describes every step); this script is
its command line: `jaxrl_cc.study.config.StudyConfig` parsed by tyro, then
`jaxrl_cc.study.pipeline.run_study`. A bad option prints one line `error: ...` and exits with 2, before
anything is trained (run folders in RUN_ROOT holding another algorithm's or preset's run included).
"""

from __future__ import annotations

import sys

from jaxrl_cc import cli
from jaxrl_cc.study.config import StudyConfig


def main(argv: list[str] | None = None) -> None:
    """Parse the command line and run the study."""
    # the options alone, as --help has always listed them; checked (StudyConfig.validate) before anything loads
    config = cli.parse(StudyConfig, argv, description="")
    from jaxrl_cc.study.pipeline import run_study

    run_study(config)


if __name__ == "__main__":
    sys.exit(cli.run(main))
