"""The registries: an algorithm and an environment are added by one module and one entry each.

`tests/example_algo.py` is a whole algorithm module; registering it (one line, as docs/algorithms.md
shows) makes the runner, the CLI's `--algo` and policy loading find it. A PointMass variant is
registered as an env the same way. Both train a short run on the CPU through `runner.train`.
"""

from __future__ import annotations

import functools

import jax
import numpy as np
import pytest

from jaxrl_cc import algos
from jaxrl_cc.runs import policy_io, runner
from jaxrl_cc.algos.base import AgentModule, Algorithm, OnPolicyModule
from jaxrl_cc.envs import Env, base, make_env
from jaxrl_cc.envs.point_mass import PointMass
from jaxrl_cc.runs.spec import RunSpec


def test_every_registered_algorithm_implements_its_protocol():
    for name in algos.names():
        entry = algos.get(name)
        module = entry.module
        assert isinstance(module, OnPolicyModule if entry.on_policy else AgentModule), name
        config = entry.make_config()
        assert algos.module_of_config(config) is module and config.validate() is config
    assert algos.names(on_policy=True) == ("ppo", "a2c")
    with pytest.raises(ValueError, match=r"unknown algo 'nope'; allowed: sac, td3, ddpg, ppo, a2c"):
        algos.get("nope")


def test_a_module_missing_part_of_the_contract_is_refused():
    entry = Algorithm("broken", "jaxrl_cc.algos.networks", on_policy=False)  # no init / update / act
    with pytest.raises(TypeError, match=r"jaxrl_cc.algos.networks does not implement AgentModule"):
        entry.module


def test_every_registered_env_implements_the_protocol_and_options_are_checked():
    for name in base.env_names():
        assert isinstance(make_env(name), Env), name
    assert make_env("walker2d") is make_env("walker2d", physics_precision="highest")  # defaults are the same env
    with pytest.raises(ValueError, match=r"make_env\('point_mass'\): unknown option\(s\) physics_precision; "
                                         r"allowed: max_episode_steps, speed"):
        make_env("point_mass", physics_precision="highest")
    with pytest.raises(ValueError, match=r"unknown env 'nope'; allowed: walker2d, hopper, halfcheetah, ant, humanoid, point_mass"):
        make_env("nope")


@pytest.fixture(scope="module")
def registered():
    algos.register(Algorithm("example_dpg", "tests.example_algo", on_policy=False))
    base.register_env("point_mass_fast", functools.partial(PointMass, speed=0.2))
    yield "example_dpg", "point_mass_fast"
    # other test files in this process see the registries as shipped
    from jaxrl_cc.algos import base as algo_base

    algo_base._REGISTRY.pop("example_dpg")
    base._REGISTRY.pop("point_mass_fast")


def test_a_registered_algorithm_trains_on_a_registered_env(registered, tmp_path):
    algo, env = registered
    spec = RunSpec(algo=algo, preset="cheap", env=env, num_seeds=2, total_env_steps=656, eval_every=200,
                   run_dir=str(tmp_path / "run"), quiet=True)
    summary = runner.train(spec)
    assert summary["algo"] == algo and summary["env"] == env
    assert np.isfinite(summary["final_eval_return"]).all() and summary["env_steps_per_program"] == 656
    # the run folder loads back through the registries: its policy acts in the registered env
    module, config, loaded_env, params = policy_io.load_actor_params(str(tmp_path / "run"))
    assert module.__name__ == "tests.example_algo" and loaded_env.speed == 0.2
    policy, _ = policy_io.policy_from_params(module, config, params, program=1)
    action = policy(jax.numpy.zeros((3, 2)))
    assert action.shape == (3, 2) and bool((abs(action) <= 1).all())
