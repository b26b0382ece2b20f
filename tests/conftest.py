import os
import sys

# The suite starts about 30 Python processes (pytest's workers, the tests' subprocesses, the notebook
# kernels), each importing jaxrl_cc from source: where the environment turns bytecode caching off
# (PYTHONDONTWRITEBYTECODE), the first import writes the bytecode and the later ones read it (about
# 0.4 s per process).
if os.environ.pop("PYTHONDONTWRITEBYTECODE", None) is not None:
    sys.dont_write_bytecode = False

# Keep CPU tests small and single-threaded-friendly; never preallocate.
os.environ.setdefault("XLA_PYTHON_CLIENT_PREALLOCATE", "false")
# The suite runs on the CPU: naming the platform spares every process (pytest's workers and the
# subprocesses the tests start) JAX's search for other backends, about 0.8 s each.
os.environ.setdefault("JAX_PLATFORMS", "cpu")
# CPU compile time dominates the suite (MJX steps are large programs); cheaper backend passes
# cut it by a third to a half without changing what the tests check; the legacy (non-emitter)
# fusion path and a single codegen split compile MJX programs another 2-4x faster on CPU; without
# the while loops' invariant code motion (MJX's solver loops are large) Walker2d's batched step
# compiles in 7.7 s instead of 10.3 s on 2 cores, and runs as fast.
os.environ.setdefault("XLA_FLAGS", "--xla_backend_optimization_level=0 --xla_llvm_disable_expensive_passes=true "
                      "--xla_cpu_use_fusion_emitters=false --xla_cpu_parallel_codegen_split_count=1 "
                      "--xla_disable_hlo_passes=while-loop-invariant-code-motion")
# Identical programs compiled in several tests (and in the subprocesses of the resume tests)
# are compiled once per session: a persistent compilation cache in a fresh temporary folder.
import tempfile  # noqa: E402

if "JAX_COMPILATION_CACHE_DIR" not in os.environ:  # xdist workers inherit the controller's folder
    os.environ["JAX_COMPILATION_CACHE_DIR"] = tempfile.mkdtemp(prefix="jaxrl_cc_jit_")
os.environ.setdefault("JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS", "0.5")
# MuJoCo Warp's kernels, compiled on the CPU by warp-lang (~1 s each, some 40 modules for a task), likewise: once
# per session, in a fresh folder that the workers and subprocesses share (warp's kernel cache, WARP_CACHE_PATH).
if "WARP_CACHE_PATH" not in os.environ:
    os.environ["WARP_CACHE_PATH"] = tempfile.mkdtemp(prefix="jaxrl_cc_warp_")
os.environ.setdefault("JAX_PERSISTENT_CACHE_MIN_ENTRY_SIZE_BYTES", "0")

import jaxrl_cc  # noqa: E402,F401  (before jax starts: its CPU deadlock workaround, jaxrl_cc/common/_xla_cpu.py)
import jax  # noqa: E402
import pytest  # noqa: E402

from jaxrl_cc.common._gc import fewer_collections  # noqa: E402


@pytest.fixture(scope="session", autouse=True)
def _fewer_collections():
    """The whole session traces programs: the heap imported by collection time (jax, MJX, every test
    module) is frozen and young collections are rarer, as during the runner's compile (jaxrl_cc/common/_gc.py)."""
    with fewer_collections():
        yield


@pytest.fixture(scope="session")
def walker():
    """`make_env("walker2d")`: the one instance per process that the runner, `policy_io` and `render` use too."""
    from jaxrl_cc.envs import make_env

    return make_env("walker2d")


TRACES: dict[str, int] = {}


@pytest.fixture(scope="session")
def batched_step(walker):
    """One compiled batched step shared by the environment tests (MJX compiles slowly on CPU).

    Every trace is counted per input signature (tree structure and shapes) in `TRACES`, so a
    test can check that no signature is ever traced twice.
    """

    def step(state, action):
        leaves, tree = jax.tree.flatten((state, action))
        sig = f"{tree}|{[x.shape for x in leaves]}"
        TRACES[sig] = TRACES.get(sig, 0) + 1
        return jax.vmap(walker.step)(state, action)

    jitted, device = jax.jit(step), jax.devices()[0]

    def committed(state, action):
        # jit keeps apart the programs for inputs committed to a device (what a jitted call
        # returns) and uncommitted ones (fresh arrays): committing every input makes a state that
        # a step returned and one built by reset_to share one compiled program
        return jitted(*jax.device_put((state, action), device))

    return committed


@pytest.fixture(scope="session")
def single_step(walker):
    """The unbatched Walker2d step, `walker.step` (its own compiled program, `walker._step_jit`), inputs
    committed as in `batched_step`: shared by the tests that compare single trajectories (per-env steps,
    Gymnasium rollouts) and by `render.rollout`, which commits its start state (a step's outputs are)."""
    device = jax.devices()[0]

    def committed(state, action):
        return walker.step(*jax.device_put((state, action), device))

    committed.jitted = walker._step_jit  # for `_cache_size()`: one compiled program across the tests using it
    return committed


# With `--dist loadgroup` (pyproject.toml) every file is one unit of work for the xdist workers, as
# with loadfile, except that these files form one unit: they step the walker through the session's
# `batched_step` and `single_step`, compiled once in the worker that runs them all (test_render.py
# through `render.rollout`, which steps the same instance with the same unbatched program; test_cli.py
# lowers the runner's Walker2d programs, which reuse the trace of that instance's step).
SHARED_WALKER_PROGRAMS = {"test_env.py", "test_robustness.py", "test_study_extras.py", "test_render.py", "test_cli.py"}
# Likewise the files that compile MuJoCo Warp's kernels for Ant: one worker compiles them once, into the session's
# kernel cache (WARP_CACHE_PATH), and runs them all.
SHARED_WARP_KERNELS = {"test_warp.py", "test_conformance.py"}


# The units of work that take longest on a 2-core CPU, longest first (seconds, measured with the whole suite
# running). They are handed out first, so that the workers end together instead of one waiting for the other;
# pyproject.toml's --no-loadscope-reorder keeps this order (xdist would reorder the units by their test counts).
LONGEST_FIRST = {"walker_programs": 89, "warp_kernels": 65, "test_resume.py": 44, "test_sharding.py": 29,
                 "test_distributed.py": 26, "test_ppo.py": 24, "test_train.py": 23, "test_notebooks_a.py": 15, "test_randomize.py": 13,
                 "test_distributional.py": 13, "test_readme.py": 12, "test_offpolicy_switches.py": 12,
                 "test_faults.py": 12, "test_rk4.py": 11, "test_sac.py": 10, "test_inloop_eval.py": 10,
                 "test_determinism.py": 9, "test_physics_precision.py": 8, "test_uncertainty.py": 7, "test_nstep.py": 6,
                 "test_grad_physics.py": 6, "test_bench_compile_time.py": 6, "test_ablation.py": 6}


def pytest_collection_modifyitems(config, items):
    groups = {}
    for item in items:
        name = item.path.name
        groups[item.nodeid] = group = ("walker_programs" if name in SHARED_WALKER_PROGRAMS else
                                       "warp_kernels" if name in SHARED_WARP_KERNELS else name)
        item.add_marker(pytest.mark.xdist_group(group))
    items.sort(key=lambda item: -LONGEST_FIRST.get(groups[item.nodeid], 0))  # stable: files keep their order
