"""The CPU deadlock workaround of `jaxrl_cc.common._xla_cpu` (jaxlib < 0.11, batched Cholesky)."""

import os
import subprocess
import sys
import textwrap
from importlib import metadata

import pytest

from jaxrl_cc.common import _xla_cpu

FLAG = _xla_cpu.FLAG


def test_versions_that_need_it():
    assert _xla_cpu.needs_workaround("0.10.2")
    assert _xla_cpu.needs_workaround("0.9.2")
    assert not _xla_cpu.needs_workaround("0.11.0")
    assert not _xla_cpu.needs_workaround("0.11.2.dev20260101")
    assert not _xla_cpu.needs_workaround("1.0.0")


def test_flags_are_appended_and_a_users_choice_is_kept():
    assert _xla_cpu.flags_with_workaround("") == f"{FLAG}=false"
    assert _xla_cpu.flags_with_workaround("--xla_cpu_ftz=true") == f"--xla_cpu_ftz=true {FLAG}=false"
    for given in (f"{FLAG}=true", f"--a=1 {FLAG}=false --b=2", FLAG):
        assert _xla_cpu.flags_with_workaround(given) == given
    # a flag whose name only starts like ours is not ours
    assert _xla_cpu.flags_with_workaround(f"{FLAG}_x=1") == f"{FLAG}_x=1 {FLAG}=false"


def test_apply_changes_the_environment_only_where_jaxlib_needs_it():
    env = {"XLA_FLAGS": "--xla_cpu_ftz=true"}
    changed = _xla_cpu.apply(env)
    if _xla_cpu.needs_workaround(metadata.version("jaxlib")):
        assert changed and env["XLA_FLAGS"] == f"--xla_cpu_ftz=true {FLAG}=false"
        assert not _xla_cpu.apply(env)  # applied once
    else:
        assert not changed and env["XLA_FLAGS"] == "--xla_cpu_ftz=true"
    # this process imported jaxrl_cc before starting jax (conftest), so the flag is in effect here
    if _xla_cpu.needs_workaround(metadata.version("jaxlib")):
        assert f"{FLAG}=false" in os.environ["XLA_FLAGS"].split()


# Two independent chains, each a large elementwise kernel (run in parallel on the pool) followed by a
# batched Cholesky factorization: on jaxlib 0.10.x with 2 cores this hangs from a batch of ~1024
# without the workaround (every thread asleep in ParallelBatchMap), as MJX's step did at 1450 envs.
PROGRAM = textwrap.dedent("""
    import os
    import jaxrl_cc  # noqa: F401  (applies the workaround before jax starts)
    import jax, jax.numpy as jnp
    B, n = 1450, 9
    def spd(k):
        a = jax.random.normal(k, (B, n, n))
        return a @ a.swapaxes(-1, -2) + n * jnp.eye(n)
    k1, k2 = jax.random.split(jax.random.key(0))
    @jax.jit
    def f(x, y):
        def body(c, _):
            x, y = c
            x = jnp.tanh(x) * 0.01 + x
            y = jnp.tanh(y) * 0.01 + y
            fx = jax.scipy.linalg.cho_factor(x)[0]
            fy = jax.scipy.linalg.cho_factor(y)[0]
            return (x + 1e-3 * fx, y + 1e-3 * fy), None
        return jax.lax.scan(body, (x, y), None, length=20)[0]
    out = jax.block_until_ready(f(spd(k1), spd(k2)))
    print("finite", bool(jnp.isfinite(out[0]).all() & jnp.isfinite(out[1]).all()), os.environ.get("XLA_FLAGS", ""))
""")


def test_concurrent_batched_cholesky_completes_in_a_fresh_process():
    env = {k: v for k, v in os.environ.items() if k != "XLA_FLAGS"}
    env["JAX_PLATFORMS"] = "cpu"
    r = subprocess.run([sys.executable, "-c", PROGRAM], env=env, capture_output=True, text=True, timeout=180)
    assert r.returncode == 0, r.stderr[-2000:]
    assert r.stdout.startswith("finite True"), r.stdout


def test_a_late_import_warns_that_the_flag_comes_too_late():
    if not _xla_cpu.needs_workaround(metadata.version("jaxlib")):
        pytest.skip("jaxlib >= 0.11: nothing is applied, so there is nothing to warn about")
    env = {k: v for k, v in os.environ.items() if k != "XLA_FLAGS"}
    env["JAX_PLATFORMS"] = "cpu"
    late = "import warnings, jax, jax.numpy as jnp\njnp.zeros(1).block_until_ready()\n" \
           "with warnings.catch_warnings(record=True) as w:\n    warnings.simplefilter('always')\n" \
           "    import jaxrl_cc\nprint([str(x.message) for x in w if issubclass(x.category, RuntimeWarning)])"
    r = subprocess.run([sys.executable, "-c", late], env=env, capture_output=True, text=True, timeout=180)
    assert r.returncode == 0, r.stderr[-2000:]
    assert "comes too late" in r.stdout and FLAG in r.stdout, r.stdout
