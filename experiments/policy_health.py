"""Is a bad evaluation the mean action, or the whole policy? Every program of a run, in Gymnasium.

    python experiments/policy_health.py RUN_DIR                      # 10 episodes each way, per seed
    python experiments/policy_health.py RUN_DIR --episodes 5 --out health.json

See `jaxrl_cc.bench.policy_health` for what is played.
"""

import sys

from jaxrl_cc import cli
from jaxrl_cc.bench import policy_health

if __name__ == "__main__":
    sys.exit(cli.script(policy_health.Args, policy_health.main))
