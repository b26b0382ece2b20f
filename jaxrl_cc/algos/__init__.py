"""Agents: SAC, TD3/DDPG, PPO/A2C, their networks, distributional critics, normalizer and replay buffer.
Imports common only. The contract each implements and the registry are in `jaxrl_cc.algos.base`.

    from jaxrl_cc import algos
    algo = algos.get("sac")                 # Algorithm(name, module_name, on_policy, config_factory)
    config = algo.make_config(gamma=0.98)   # the module's Config, validated
    state = algo.module.init(key, config, obs_dim, act_dim)
"""

from jaxrl_cc.algos.base import (Algorithm, act_deterministic, deterministic_act, get, is_on_policy,  # noqa: F401
                                 module_of_config, names, register)
