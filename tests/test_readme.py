"""The README's Python code runs: every ```python block of README.md, each in a fresh namespace.

A README that drifts from the code (a renamed function, a changed signature) fails here. Blocks
fenced as ```python no-test (or shown as plain text) are left out; the quickstart must not be.
"""

from __future__ import annotations

import os
import re

import pytest

README = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "README.md")
FENCE = re.compile(r"^```python[ \t]*\n(.*?)^```[ \t]*$", re.DOTALL | re.MULTILINE)


def python_blocks(text: str) -> list[str]:
    """The bodies of the blocks opened by exactly ```python (not ```python no-test)."""
    return FENCE.findall(text)


def test_fence_pattern():
    text = "```python\na = 1\n```\n```python no-test\nb = 2\n```\n```\nc = 3\n```\n"
    assert python_blocks(text) == ["a = 1\n"]


with open(README, encoding="utf-8") as f:
    BLOCKS = python_blocks(f.read())


def test_readme_has_python_blocks():
    assert BLOCKS, "README.md has no ```python block: the quickstart is gone"


@pytest.mark.parametrize("index", range(len(BLOCKS)), ids=[f"block{i}" for i in range(len(BLOCKS))])
def test_readme_block_runs(index):
    code = compile(BLOCKS[index], f"README.md python block {index}", "exec")
    exec(code, {"__name__": f"readme_block_{index}"})
