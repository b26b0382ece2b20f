"""Watch a trained policy: an MP4 (or GIF) and a filmstrip PNG of one deterministic episode.

    python experiments/render.py runs/sac-default-20250101-120000
    python experiments/render.py RUN_DIR --program 2                       # the third seed of a vmapped run
    python experiments/render.py RUN_DIR --perturbation mass --severity 0.5   # 1.5x heavier walker
    python experiments/render.py RUN_DIR --steps 300 --width 320 --height 240 --out-dir /tmp/videos

Perturbations (severity 0 is nominal, larger is harder; jaxrl_cc.envs.robustness.SUITE): mass,
friction, actuator, obs_noise, action_noise, push (N s per shove, one a second), init_noise.
Headless rendering uses MUJOCO_GL=egl unless MUJOCO_GL is set. Writes
OUT_DIR/{ALGO}_{LABEL}_{PERTURBATION}_return{R}_length{L}.{mp4|gif,png} (OUT_DIR defaults
to RUN_DIR/videos) and prints the paths. Every option is checked before the run is loaded
(`Args.KINDS`): a bad one prints one line `error: ...` and exits with 2.
"""

from __future__ import annotations

import sys
from dataclasses import dataclass
from typing import Annotated

import tyro

from jaxrl_cc import cli
from jaxrl_cc.common import checks
from jaxrl_cc.evaluation import render
from jaxrl_cc.runs import policy_io


@dataclass
class Args:
    run_dir: tyro.conf.Positional[Annotated[str, tyro.conf.arg(metavar="RUN_DIR")]]
    """folder written by experiments/run.py (config.json + checkpoint/, or policy.msgpack in a slimmed run)"""
    program: int = 0
    """which program of the vmapped run (seed index; with a sweep, the order of config.json's labels)"""
    perturbation: str = "none"
    """none, mass, friction, actuator, obs_noise, action_noise, push or init_noise"""
    severity: float = 0.0
    """strength of the perturbation; 0 is nominal"""
    steps: int = 1000
    """maximum episode length in environment steps (the episode also ends when the walker falls)"""
    width: int = 480
    """image width in pixels"""
    height: int = 480
    """image height in pixels"""
    frame_every: int = 4
    """keep every k-th environment step (dt = 8 ms; 4 plays at 31 fps in real time)"""
    filmstrip_frames: int = 8
    """evenly spaced frames in the filmstrip PNG"""
    seed: int = 0
    """PRNG seed of the episode's initial state (and of observation/action noise)"""
    out_dir: str | None = None
    """output folder (default RUN_DIR/videos)"""

    # the numeric fields and their kinds of value (jaxrl_cc.common.checks): each checked before the rollout
    KINDS = {"program": "index", "severity": "finite", "steps": "count", "width": "pixels", "height": "pixels",
             "frame_every": "count", "filmstrip_frames": "count", "seed": "index"}

    def validate(self) -> Args:
        """Raise a ValueError naming the option, its value and what is allowed (`KINDS`, the perturbation)."""
        checks.check_fields(self, self.KINDS)
        render.make_perturbation(None if self.perturbation == "none" else self.perturbation, self.severity)
        return self


def main(argv: list[str] | None = None) -> render.RenderResult:
    args = cli.parse(Args, argv)  # checked (Args.validate) before the run is loaded
    result = policy_io.render_run(args.run_dir, program=args.program, perturbation=args.perturbation,
                               severity=args.severity, num_steps=args.steps, width=args.width, height=args.height,
                               out_dir=args.out_dir, frame_every=args.frame_every,
                               filmstrip_frames=args.filmstrip_frames, seed=args.seed)
    print(f"return {result.episode_return:.1f}, length {result.episode_length} "
          f"({'fell' if result.terminated else 'did not fall'})")
    print(result.video)
    print(result.filmstrip)
    return result


if __name__ == "__main__":
    sys.exit(cli.run(main, also=(render.RenderUnavailable,)))
