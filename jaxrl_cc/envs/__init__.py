"""Environments: the contract and registry (`base`), the Gymnasium tasks on MJX, PointMass, wrappers, and perturbations.
Imports common only; `perturb`, `boxes`, `robustness` (the grid) and `randomize` change a task's physics.
"""

from jaxrl_cc.envs.base import Env, EnvState, env_names, make_env, register_env  # noqa: F401
from jaxrl_cc.envs.options import env_options  # noqa: F401
