"""Execute the other half of the notebooks (see `test_notebooks_a.py`), and check that the halves cover them all."""

from __future__ import annotations

import glob
import os

import pytest

from tests.test_notebooks_a import NOTEBOOK_DIR, NOTEBOOKS_A, kernel  # noqa: F401  (the fixture)

NOTEBOOKS_B = ["03_clipped_double_q.ipynb", "05_sweeps_with_vmap.ipynb"]


def test_every_notebook_is_executed_by_a_test():
    present = sorted(os.path.basename(p) for p in glob.glob(os.path.join(NOTEBOOK_DIR, "*.ipynb")))
    assert sorted(NOTEBOOKS_A + NOTEBOOKS_B) == present


@pytest.mark.parametrize("name", NOTEBOOKS_B)
def test_notebook_runs(kernel, name):  # noqa: F811
    kernel.execute(name)
