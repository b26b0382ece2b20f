"""Play an exported policy in Gymnasium's MuJoCo env, without JAX.

    python -m jaxrl_cc.deploy.run runs/sac-.../policy.onnx --episodes 10
    python -m jaxrl_cc.deploy.run policy.npz --env Walker2d-v5 --episodes 10 --perturb mass=1.25 --json out.json

`--env` defaults to the Gymnasium task the policy's metadata names. `--perturb NAME=SCALE` (repeat it)
scales the model: mass, friction or actuator (`jaxrl_cc.deploy.play`). Episode e resets with
`--seed + e`. Prints each episode's return and length and their mean; `--json` writes them too.
Bad input is one line on stderr and exit status 2, before any env is made.
"""

from __future__ import annotations

import argparse
import sys
from typing import Any

import numpy as np

from jaxrl_cc.common import checks

from jaxrl_cc.deploy import play as gym_play
from jaxrl_cc.deploy import policy as deployed
from jaxrl_cc.common import atomic


class _Parser(argparse.ArgumentParser):
    """argparse's parse errors as one ValueError line (its own exit prints the usage too)."""

    def error(self, message: str) -> None:
        raise ValueError(f"{message} (see --help)")


def parser() -> argparse.ArgumentParser:
    p = _Parser(prog="python -m jaxrl_cc.deploy.run", description=__doc__.splitlines()[0])
    p.add_argument("policy", help="policy.onnx or policy.npz (experiments/export.py), with its .json beside it")
    p.add_argument("--env", default=None, help="Gymnasium id, e.g. Walker2d-v5 (default: the policy's task)")
    p.add_argument("--episodes", type=int, default=10, help="episodes to play (default 10)")
    p.add_argument("--seed", type=int, default=0, help="episode e resets with seed + e (default 0)")
    p.add_argument("--max-steps", type=int, default=1000, help="steps per episode at most (default 1000)")
    p.add_argument("--perturb", action="append", default=[], metavar="NAME=SCALE",
                   help=f"scale the model: {', '.join(gym_play.PERTURBATIONS)} (repeatable)")
    p.add_argument("--json", default=None, metavar="PATH", help="also write the results to PATH (atomically)")
    return p


def env_id(meta: dict[str, Any], asked: str | None) -> str:
    """`--env`, else the Gymnasium task of the policy's metadata; ValueError if there is none."""
    found = asked or (meta.get("env") or {}).get("gymnasium_id")
    if not found:
        raise ValueError(f"--env is needed: the policy's env {(meta.get('env') or {}).get('name')!r} "
                         "follows no Gymnasium task")
    return found


def check_env(name: str, meta: dict[str, Any]) -> None:
    """Raise ValueError unless `name` is a registered Gymnasium id whose sizes match the policy's."""
    import gymnasium as gym

    try:
        spec = gym.spec(name)
    except gym.error.Error as err:
        raise ValueError(f"--env {name!r} is not a Gymnasium id ({err})") from None
    env = gym.make(spec)
    try:
        sizes = (env.observation_space.shape[0], env.action_space.shape[0])
    finally:
        env.close()
    want = (meta["observation"]["size"], meta["action"]["size"])
    if sizes != want:
        raise ValueError(f"--env {name!r} has observation and action sizes {sizes}; the policy needs {want}")


def main(argv: list[str] | None = None) -> dict[str, Any]:
    args = parser().parse_args(argv)
    deployed.check_path(args.policy)
    perturb = gym_play.parse_perturb(args.perturb)
    gym_play.check_counts(args.episodes, args.max_steps)
    checks.check("seed", args.seed, "index")
    policy = deployed.load(args.policy)
    name = env_id(policy.meta, args.env)
    check_env(name, policy.meta)
    r = gym_play.play(policy, name, args.episodes, args.seed, args.max_steps, perturb=perturb)
    for e in range(args.episodes):
        print(f"episode {e}: return {r.returns[e]:.2f}, length {r.lengths[e]}" + (" (fell)" if r.terminated[e] else ""))
    print(f"mean return {r.returns.mean():.2f} +- {r.returns.std():.2f} over {args.episodes} episodes in {name}")
    out = {"policy": args.policy, "env": name, "episodes": args.episodes, "seed": args.seed,
           "max_steps": args.max_steps, "perturb": perturb, "returns": r.returns.tolist(),
           "lengths": r.lengths.tolist(), "terminated": r.terminated.tolist(), "mean_return": float(np.mean(r.returns))}
    if args.json:
        atomic.write_json(args.json, out)
    return out


def cli(argv: list[str] | None = None) -> int:
    """`main` with bad input as one line on stderr and exit status 2 (argparse's own errors exit 2 too)."""
    try:
        main(argv)
    except (ValueError, OSError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(cli())
