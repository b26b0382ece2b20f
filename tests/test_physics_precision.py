"""`physics_precision`: the physics' matrix products carry the requested precision in the lowered program.

A CPU has no TF32, so both settings give the same numbers here (the GPU figures are in
`benchmarks/physics_precision_*.json`); what a CPU can check is the program itself: every
`dot_general` of `Walker2d.step` is lowered with precision HIGHEST (or DEFAULT), and a matrix
product outside the env, such as a network's, keeps the precision of its own context. Lowering
traces the step without compiling it (a few seconds).
"""

from __future__ import annotations

import json
import re
from collections import Counter

import jax
import jax.numpy as jnp
import pytest

from jaxrl_cc.runs import plan, policy_io, runner
from jaxrl_cc.runs import folder as runs
from jaxrl_cc.envs import env_options, make_env
from jaxrl_cc.envs.walker2d import PHYSICS_PRECISIONS, Walker2d

DOT = re.compile(r"stablehlo\.dot_general[^\n]*?: \((tensor<[^>]*>), (tensor<[^>]*>)\)")
PRECISION = re.compile(r"precision = \[(\w+), (\w+)\]")


def _dots(text: str) -> list[tuple[str, str, str]]:
    """(lhs type, rhs type, precision) of every dot_general in StableHLO `text`."""
    out = []
    for line in text.splitlines():
        if "stablehlo.dot_general" not in line:
            continue
        operands, prec = DOT.search(line), PRECISION.search(line)
        assert operands is not None, line
        out.append((operands.group(1), operands.group(2), prec.group(1) if prec else "DEFAULT"))
    return out


@pytest.fixture(scope="module")
def lowered():
    """StableHLO of one env step followed by a 17x6 'network' product, for each setting."""
    texts = {}
    for p in PHYSICS_PRECISIONS:
        env = Walker2d(physics_precision=p)
        state = jax.eval_shape(env.reset, jax.random.PRNGKey(0))

        def policy_then_step(state, w, env=env):
            action = jnp.tanh(state.obs @ w)  # [17] @ [17, 6]: outside the env, at the caller's precision
            return env.step(state, action)

        w = jax.ShapeDtypeStruct((env.observation_size, env.action_size), jnp.float32)
        texts[p] = jax.jit(policy_then_step).lower(state, w).as_text()
    return texts


@pytest.mark.parametrize("precision,expected", [("highest", "HIGHEST"), ("default", "DEFAULT")])
def test_every_physics_product_carries_the_requested_precision(lowered, precision, expected):
    dots = _dots(lowered[precision])
    physics = [d for d in dots if d[:2] != ("tensor<17xf32>", "tensor<17x6xf32>")]
    assert len(physics) > 50, "MJX's step has many matrix products; the pattern found too few"
    assert Counter(p for _, _, p in physics) == {expected: len(physics)}


def test_the_callers_products_keep_their_own_precision(lowered):
    for text in lowered.values():
        net = [d for d in _dots(text) if d[:2] == ("tensor<17xf32>", "tensor<17x6xf32>")]
        assert [p for _, _, p in net] == ["DEFAULT"]
    with jax.default_matmul_precision("tensorfloat32"):  # the caller's own setting (HIGH) stays the caller's
        env = Walker2d()
        state = jax.eval_shape(env.reset, jax.random.PRNGKey(0))
        text = jax.jit(lambda s, w: env.step(s, jnp.tanh(s.obs @ w))).lower(
            state, jax.ShapeDtypeStruct((17, 6), jnp.float32)).as_text()
    kinds = Counter(p for a, b, p in _dots(text) if (a, b) != ("tensor<17xf32>", "tensor<17x6xf32>"))
    assert set(kinds) == {"HIGHEST"}
    assert [p for a, b, p in _dots(text) if (a, b) == ("tensor<17xf32>", "tensor<17x6xf32>")] == ["HIGH"]


def test_bad_precision_is_named():
    with pytest.raises(ValueError, match=r"physics_precision='tf32'.*allowed: highest, default"):
        Walker2d(physics_precision="tf32")
    with pytest.raises(ValueError, match=r"--physics-precision.*'fast'.*allowed: highest, default"):
        env_options("walker2d", "fast")


def test_run_folders_record_the_precision_and_are_rebuilt_with_it():
    assert env_options("walker2d", "default") == {"physics_precision": "default"}
    assert env_options("point_mass", "highest") == {}
    cfg = {"env": "walker2d", "env_options": {"physics_precision": "default"}}
    assert runs.saved_env_options(json.loads(json.dumps(cfg))) == {"physics_precision": "default"}
    # a run folder written before the option existed ran the backend's default (TF32 on a tensor-core GPU)
    assert runs.saved_env_options({"env": "walker2d"}) == {"physics_precision": "default"}
    assert make_env("walker2d", physics_precision="default").physics_precision == "default"
    assert make_env("walker2d").physics_precision == "highest"


def test_every_committed_result_says_which_physics_precision_it_used():
    """Top-level records under benchmarks/ (run folders' config.json speaks through `env_options`)."""
    import pathlib

    root = pathlib.Path(__file__).resolve().parents[1] / "benchmarks"
    missing = []
    for path in sorted(root.rglob("*.json")):
        if path.name in ("config.json", "summary.json") and path.parent != root:
            continue
        record = json.loads(path.read_text())
        if record.get("simulator") == "gymnasium":  # measured in Gymnasium's float64 CPU env, not on MJX
            continue
        value = record.get("physics_precision")
        values = value if isinstance(value, list) else [value]
        if not values or any(v not in PHYSICS_PRECISIONS for v in values):
            missing.append(f"{path.relative_to(root)}: {value!r}")
    assert not missing, "records without a valid physics_precision: " + "; ".join(missing)
