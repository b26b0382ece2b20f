"""Export a run's deterministic policy to a file that runs without JAX (jaxrl_cc.runs.export).

    python experiments/export.py RUN_DIR --format onnx                 # RUN_DIR/policy.onnx + policy.onnx.json
    python experiments/export.py RUN_DIR --format numpy --program 2    # RUN_DIR/policy_program2.npz + .json
    python experiments/export.py RUN_DIR --format onnx --out /tmp/walker.onnx --overwrite
    python experiments/export.py RUN_DIR --format msgpack              # RUN_DIR/policy.msgpack, every program

`--program P` picks the program (config.json's labels, in order: seeds, or seeds x sweep values);
the first by default. Then play it: `python -m jaxrl_cc.deploy.run RUN_DIR/policy.onnx --episodes 10`.
"""

from __future__ import annotations

import sys
from dataclasses import dataclass
from typing import Annotated

import tyro

from jaxrl_cc import cli
from jaxrl_cc.runs import export


@dataclass
class Args:
    run_dir: tyro.conf.Positional[Annotated[str, tyro.conf.arg(metavar="RUN_DIR")]]
    """folder written by experiments/run.py (config.json + checkpoint/, or policy.msgpack in a slimmed run)"""
    format: str = "onnx"
    """onnx (onnxruntime), numpy (an npz and jaxrl_cc.deploy's forward pass) or msgpack (every program, for JAX)"""
    program: int = 0
    """which program of the run (seed index; with a sweep, the order of config.json's labels)"""
    out: str | None = None
    """the file to write (default RUN_DIR/policy.onnx, or policy_programP.onnx for P > 0)"""
    overwrite: bool = False
    """replace an existing file (otherwise it is refused)"""


def main(args: Args) -> list[str]:
    paths = export.export(args.run_dir, args.format, args.program, args.out, args.overwrite)
    print("\n".join(paths))
    return paths


if __name__ == "__main__":
    sys.exit(cli.script(Args, main))
