"""Train an agent on MJX Walker2d-v5 (or the cheap PointMass task), many seeds in one program.

    python experiments/run.py --algo sac                       # GPU default: 5M steps per seed
    python experiments/run.py --algo td3 --num-seeds 5
    python experiments/run.py --algo sac --preset tiny         # ~2-3 minutes on a 2-core CPU (compiling)
    python experiments/run.py --algo sac --sweep actor_lr=1e-4,3e-4,1e-3 --num-seeds 3
    python experiments/run.py --algo sac --set gamma=0.98 --set tau=0.01
    python experiments/run.py --algo sac --num-seeds 8 --devices all    # seeds sharded over every GPU
    python experiments/run.py --algo ppo --devices all --shard-envs     # one PPO run, envs sharded

The flags are the fields of `jaxrl_cc.runs.spec.RunSpec`. Writes RUN_DIR/{config.json, metrics.csv,
learning_curve.png, summary.json, checkpoint/} (see `jaxrl_cc.runs.folder`) and TensorBoard events when
tensorboardX is installed.
"""

from __future__ import annotations

import sys

from jaxrl_cc import cli
from jaxrl_cc.runs import runner
from jaxrl_cc.runs.spec import RunSpec


def main(argv: list[str] | None = None) -> dict:
    spec = cli.parse(RunSpec, argv)  # tyro's errors as one line, then spec.validate()
    given = RunSpec.given(sys.argv[1:] if argv is None else argv)  # with --resume each must agree with the run
    summary = runner.train(spec, explicit=given)
    if spec.video:
        from jaxrl_cc.runs import policy_io

        result = policy_io.render_run(summary["run_dir"], program=0)
        summary["video"], summary["filmstrip"] = result.video, result.filmstrip
        print(f"video: {result.video}\nfilmstrip: {result.filmstrip}")
    return summary


if __name__ == "__main__":
    sys.exit(cli.run(main))
