"""Execute the notebooks that train or differentiate through Walker2d (03 and 05: vmapped TD3 and DDPG runs, a
16-run sweep and its Python-loop twin; 04: tangents of Walker2d rollouts; about 55 s of CPU on 2 cores) with
the slow tests, and check that the two files name every notebook.

The default suite checks what they build on: vmapped seeds and sweeps equal separate runs
(tests/test_train.py), the clipped double-Q target by hand and DDPG's single critic (tests/test_td3.py),
derivatives through MJX's step against central differences (tests/test_grad_physics.py).
"""

from __future__ import annotations

import glob
import os

import pytest

from tests.test_notebooks_a import NOTEBOOK_DIR, NOTEBOOKS_A, kernel  # noqa: F401  (the fixture)

NOTEBOOKS_B = ["03_clipped_double_q.ipynb", "04_grad_through_mjx.ipynb", "05_sweeps_with_vmap.ipynb"]


def test_every_notebook_is_executed_by_a_test():
    present = sorted(os.path.basename(p) for p in glob.glob(os.path.join(NOTEBOOK_DIR, "*.ipynb")))
    assert sorted(NOTEBOOKS_A + NOTEBOOKS_B) == present


@pytest.mark.slow
@pytest.mark.parametrize("name", NOTEBOOKS_B)
def test_notebook_runs(kernel, name):  # noqa: F811
    kernel.execute(name)
