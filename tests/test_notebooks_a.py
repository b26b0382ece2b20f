"""Execute the notebooks under notebooks/ top to bottom (CPU, small sizes); a failing cell fails the test.

This file runs 01 and 02 (PointMass and small batches) in one kernel; `test_notebooks_b.py` runs the
others, which train or differentiate through Walker2d, with the slow tests. `NOTEBOOKS_A` and
`NOTEBOOKS_B` together must name every notebook (checked in `test_notebooks_b.py`).
"""

from __future__ import annotations

import os

import nbformat
import pytest
from nbclient import NotebookClient

from jaxrl_cc.common._gc import YOUNG

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
NOTEBOOK_DIR = os.path.join(REPO, "notebooks")
NOTEBOOKS_A = ["01_dpg_by_hand.ipynb", "02_inside_sac.ipynb"]
# Halves XLA's CPU compile time, which dominates these notebooks, for a slightly slower run. conftest.py's
# default XLA_FLAGS include it; it is added here when XLA_FLAGS came from elsewhere.
FAST_COMPILE = "--xla_cpu_use_fusion_emitters=false"


def kernel_env() -> dict[str, str]:
    """The test's environment for the kernel: the repo importable, a headless matplotlib, fast-compile XLA flags.

    The XLA flags of `conftest.py` are inherited; the persistent compilation cache is left out (every
    program here is compiled once per run, so writing it would only cost time).
    """
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([REPO] + [p for p in env.get("PYTHONPATH", "").split(os.pathsep) if p])
    env["MPLBACKEND"] = "Agg"
    flags = env.get("XLA_FLAGS", "")
    if FAST_COMPILE.split("=")[0] not in flags:
        env["XLA_FLAGS"] = f"{flags} {FAST_COMPILE}".strip()
    env.pop("JAX_COMPILATION_CACHE_DIR", None)
    return env


class Kernel:
    """One kernel for the notebooks of a test file, each notebook run in a fresh namespace (`%reset -f`
    first): the kernel's start and the imports of jax, MJX and matplotlib happen once per file."""

    def __init__(self):
        self.client = None

    def execute(self, name: str) -> nbformat.NotebookNode:
        """Run every cell of notebooks/NAME with notebooks/ as working directory; the file on disk is not
        touched. Raises nbclient's CellExecutionError, with the cell and its traceback, on any error."""
        nb = nbformat.read(os.path.join(NOTEBOOK_DIR, name), as_version=4)
        # a fresh namespace; young collections rarer while the notebook traces, as in the runner (jaxrl_cc/common/_gc.py)
        nb.cells.insert(0, nbformat.v4.new_code_cell(f"%reset -f\nimport gc\ngc.set_threshold({YOUNG}, 10, 10)\ndel gc"))
        if self.client is None:
            self.client = NotebookClient(nb, timeout=600, kernel_name="python3", record_timing=False,
                                         resources={"metadata": {"path": NOTEBOOK_DIR}})
        self.client.nb = nb
        self.client.execute(cleanup_kc=False, env=kernel_env())
        return nb

    def close(self) -> None:
        if self.client is not None:  # the kernel is stopped at once: nothing in it needs a clean exit
            from jupyter_core.utils import run_sync

            self.client.kc.stop_channels()
            run_sync(self.client.km.shutdown_kernel)(now=True)


@pytest.fixture(scope="module")
def kernel():
    k = Kernel()
    yield k
    k.close()


@pytest.mark.parametrize("name", NOTEBOOKS_A)
def test_notebook_runs(kernel, name):
    kernel.execute(name)
