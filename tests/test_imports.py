"""Importing the library starts no jax backend.

A jax array made at import time (a `jnp` constant at module level) starts every backend, and on a
GPU that preallocates 75% of its memory in whatever process imported us: a parent process that
only launches and merges workers (`experiments/ablation_td3.py --parallel`) then leaves its
children out of memory. It also makes the CPU workaround of `jaxrl_cc._xla_cpu` come too late.
"""

import os
import subprocess
import sys
import textwrap

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def test_importing_every_module_and_script_starts_no_backend():
    program = textwrap.dedent("""
        import importlib, pkgutil, sys
        import jaxrl_cc
        names = [m.name for m in pkgutil.walk_packages(jaxrl_cc.__path__, "jaxrl_cc.")]
        sys.path.insert(0, "experiments")
        sys.argv = ["x"]
        names += ["run", "compare", "ablation_td3", "soak", "determinism", "bench_seeds", "bench_multi_gpu", "bench_env", "ab_step_jit"]
        import jax._src.xla_bridge as xb
        for name in names:
            importlib.import_module(name)
            assert not xb.backends_are_initialized(), f"importing {name} started the backends"
        print("imported", len(names))
    """)
    env = dict(os.environ, PYTHONPATH=ROOT + os.pathsep + os.environ.get("PYTHONPATH", ""))
    r = subprocess.run([sys.executable, "-c", program], cwd=ROOT, env=env, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stdout + r.stderr
    assert "imported" in r.stdout
