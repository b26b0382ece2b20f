"""The one place a run's physics options (precision, implementation, MuJoCo Warp's sizes) become an env's.

    env_options("ant", "highest")   # {"physics_precision": "highest", "impl": "warp", "naconmax": None, ...}
"""

from __future__ import annotations

from typing import Any

from jaxrl_cc.envs.base import default_impl, env_accepts
from jaxrl_cc.envs.gym_mujoco import check_physics_precision


def env_options(env_name: str, physics_precision: str, impl: str | None = None, naconmax: int | None = None,
                njmax: int | None = None) -> dict[str, Any]:
    """The constructor options of env `env_name` that a run records in config.json (`env_options`), checked:
    the one place a command line's physics options become an env's.

    `physics_precision` goes to the envs that take it (the MJX ones); PointMass has no physics. MuJoCo
    Warp's options (`impl="warp"` and its sizes) are recorded only for a Warp run; the env checks them.
    `impl` None is the task's default (`default_impl`); "jax" is recorded where that is another.
    """
    check_physics_precision(physics_precision, owner="--physics-precision: Walker2d")
    out = {"physics_precision": physics_precision} if env_accepts(env_name, "physics_precision") else {}
    impl = default_impl(env_name) if impl is None else impl
    if impl != "jax" or naconmax is not None or njmax is not None:
        if not env_accepts(env_name, "impl"):
            raise ValueError(f"--impl {impl}: env {env_name!r} has no MJX physics; allowed: --impl jax")
        out.update(impl=impl, naconmax=naconmax, njmax=njmax)
    elif default_impl(env_name) != "jax":
        out["impl"] = "jax"
    return out
