"""Environments: the contract and registry (`base`), the MJX Walker2d-v5, PointMass, wrappers, the Brax adapter."""

from jaxrl_cc.envs.base import Env, EnvState, env_names, make_env, register_env  # noqa: F401
