"""Importing the library starts no jax backend and registers no jax.monitoring listener.

A jax array made at import time (a `jnp` constant at module level) starts every backend, and on a
GPU that preallocates 75% of its memory in whatever process imported us: a parent process that
only launches and merges workers (`experiments/ablation_td3.py --parallel`, `jaxrl_cc.bench.ablation`)
then leaves its children out of memory. It also makes the CPU workaround of `jaxrl_cc.common._xla_cpu` come too late.
"""

import os
import subprocess
import sys
import textwrap

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def test_importing_every_module_and_script_starts_no_backend():
    # every module of the package (the benchmarks of jaxrl_cc.bench among them), then every script of
    # experiments/, each imported from its file (experiments/ is no package)
    program = textwrap.dedent("""
        import glob, importlib, importlib.util, os, pkgutil, sys
        import jaxrl_cc
        names = [m.name for m in pkgutil.walk_packages(jaxrl_cc.__path__, "jaxrl_cc.")]
        assert {"jaxrl_cc.bench.ablation", "jaxrl_cc.bench.seeds", "jaxrl_cc.bench.env_throughput"} <= set(names)
        sys.argv = ["x"]
        import jax._src.xla_bridge as xb
        from jax._src import monitoring
        def listeners():
            return [len(monitoring.get_event_listeners()), len(monitoring.get_event_duration_listeners())]
        before = listeners()
        for name in names:
            importlib.import_module(name)
            assert not xb.backends_are_initialized(), f"importing {name} started the backends"
            assert listeners() == before, f"importing {name} registered a jax.monitoring listener"
        scripts = sorted(glob.glob(os.path.join("experiments", "*.py")))
        for path in scripts:
            spec = importlib.util.spec_from_file_location("script_" + os.path.basename(path)[:-3], path)
            module = sys.modules[spec.name] = importlib.util.module_from_spec(spec)  # (a dataclass looks itself up)
            spec.loader.exec_module(module)
            assert not xb.backends_are_initialized(), f"importing {path} started the backends"
        print("imported", len(names) + len(scripts))
    """)
    env = dict(os.environ, PYTHONPATH=ROOT + os.pathsep + os.environ.get("PYTHONPATH", ""))
    r = subprocess.run([sys.executable, "-c", program], cwd=ROOT, env=env, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stdout + r.stderr
    assert "imported" in r.stdout
