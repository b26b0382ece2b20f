"""Named configurations: `(algo_config, train_config)` for each algorithm and preset.

* `default`: what `experiments/run.py --algo ALGO` runs; sized for one GPU (Walker2d-v5).
* `tiny`:    a smoke run: about 2 to 3 minutes on a 2-core CPU, nearly all of it compiling its four programs
             (reset, warm-up, training chunk, evaluation; measured 2:25 to 2:38 for 2 seeds of SAC).
* `cheap`:   the PointMass task, for learning tests on CPU.
* `fast`:    the large-batch off-policy recipe of FastTD3 (Seo et al. 2025, arXiv:2505.22642) and FastSAC
             (arXiv:2512.01996) on one GPU: few large updates per step of 1024 envs, categorical critics
             (101 atoms), wide critics, AdamW, fast targets (tau ~0.1), gamma 0.97. Each ingredient is a
             `Config` field, documented in docs/algorithms.md; PPO and A2C, already massively parallel,
             run their `default` configs under it.
* `sample`:  CrossQ (Bhatt et al., ICLR 2024, arXiv:1902.05605) for SAC, sample-efficient on one env: one
             update per transition, batch 256, a 1M buffer, 300k steps, evaluations every 10k; BatchRenorm
             critics of 2048-2048 without targets, actor 256-256, Adam b1 0.5, learning rates 1e-3,
             policy delay 3 (`sac.Config.crossq` and its neighbours, docs/algorithms.md). TD3 and DDPG get
             the closest analogue, their `default` configs on this schedule; PPO and A2C their `default`.
"""

from __future__ import annotations

from typing import Any

from jaxrl_cc import algos
from jaxrl_cc.training import train_onpolicy
from jaxrl_cc.algos import ppo, sac, td3
from jaxrl_cc.envs import env_names
from jaxrl_cc.training.train import OffPolicyTrainConfig

_TUNED = ("sac", "td3", "ddpg", "ppo", "a2c")  # the algorithms whose configs are tuned per preset below
PRESETS = ("default", "tiny", "cheap", "fast", "sample")
ENVS = env_names()


def algo_module(name: str):
    """The module implementing algorithm `name` (`jaxrl_cc.algos.get(name).module`)."""
    return algos.get(name).module


# The `fast` preset's categorical support per task: v_max ~ 1.1 r / (1 - gamma) at gamma 0.97, with r the reward
# per step of the best published Gymnasium v5 returns over 1000 steps (Walker2d ~7,000, Hopper ~4,000,
# HalfCheetah ~12,000, Ant ~7,000, Humanoid ~10,000); v_min below what the control and contact costs reach.
FAST_SUPPORT = {"walker2d": (-20.0, 250.0), "hopper": (-20.0, 150.0), "halfcheetah": (-50.0, 450.0),
                "ant": (-50.0, 250.0), "humanoid": (-20.0, 350.0)}


def algo_config(name: str, preset: str, env: str | None = None) -> Any:
    """The algorithm's Config under `preset` (for the task `env`, default the preset's: only `fast` depends on
    it, through `FAST_SUPPORT`); an algorithm without presets of its own here gets its module's defaults
    (`Algorithm.make_config()`)."""
    entry = algos.get(name)
    if name not in _TUNED:
        return entry.make_config()
    small = preset in ("tiny", "cheap")
    if entry.on_policy:
        return _on_policy_config(name, "default" if preset in ("fast", "sample") else preset)
    if preset == "fast":
        return _fast_config(name, env or preset_env(preset))
    if preset == "sample" and name == "sac":
        return sample_config()
    hidden = (64, 64) if small else (256, 256)
    if name == "sac":
        return sac.Config(hidden_sizes=hidden, actor_lr=1e-3 if small else 3e-4, critic_lr=1e-3 if small else 3e-4,
                          alpha_lr=1e-3 if small else 3e-4, gamma=0.9 if preset == "cheap" else 0.99)
    kwargs = dict(hidden_sizes=hidden, actor_lr=1e-3 if small else 3e-4, critic_lr=1e-3 if small else 3e-4,
                  gamma=0.9 if preset == "cheap" else 0.99)
    return td3.Config(**kwargs) if name == "td3" else td3.ddpg_config(**kwargs)


def _fast_config(name: str, env: str) -> Any:
    """FastTD3's recipe (`fast_td3/hyperparams.py`: critic 1024 then halving, actor 512 then halving, 101
    atoms, tau 0.1, gamma 0.97, weight decay 0.1, target smoothing 0.001, per-env exploration std in
    [0.001, 0.4], observation normalization) and FastSAC's (critic 768, actor 512, LayerNorm, 101 atoms, tau 0.125, gamma 0.97,
    temperature starting at 0.001). The support is the task's (`FAST_SUPPORT`; Walker2d's [-20, 250] holds
    its discounted returns at gamma 0.97, rewards of at most ~7 a step: 7 / 0.03 = 233; a task not listed
    gets Walker2d's)."""
    v_min, v_max = FAST_SUPPORT.get(env, FAST_SUPPORT["walker2d"])
    support = dict(num_atoms=101, v_min=v_min, v_max=v_max, gamma=0.97, normalize_obs=True)
    if name == "sac":
        return sac.Config(hidden_sizes=(512, 256, 128), critic_hidden_sizes=(768, 384, 192), layer_norm=True,
                          tau=0.125, init_alpha=0.001, weight_decay=0.1, **support)
    kwargs = dict(hidden_sizes=(512, 256, 128), critic_hidden_sizes=(1024, 512, 256), tau=0.1, weight_decay=0.1,
                  target_noise=0.001, exploration_noise=0.4, exploration_noise_min=0.001, per_env_noise=True,
                  **support)
    return td3.Config(**kwargs) if name == "td3" else td3.ddpg_config(**kwargs)


def sample_config() -> sac.Config:
    """CrossQ's SAC (SBX's `CrossQ` defaults): BatchRenorm critics 2048-2048 (momentum 0.99, warm-up 100k
    updates, rmax 3, dmax 5) in one joint pass without targets, actor 256-256, learning rates 1e-3, Adam b1
    0.5, the actor and temperature updated every 3rd critic update."""
    return sac.Config(hidden_sizes=(256, 256), critic_hidden_sizes=(2048, 2048), crossq=True, policy_delay=3,
                      adam_b1=0.5, actor_lr=1e-3, critic_lr=1e-3, alpha_lr=1e-3)


def _on_policy_config(name: str, preset: str):
    if preset == "cheap":
        kw = dict(hidden_sizes=(32, 32), lr=3e-3, gamma=0.95)
        return ppo.Config(num_epochs=4, num_minibatches=4, **kw) if name == "ppo" else ppo.a2c_config(**kw)
    if preset == "tiny":
        kw = dict(hidden_sizes=(32, 32))
        return ppo.Config(num_epochs=2, num_minibatches=4, **kw) if name == "ppo" else ppo.a2c_config(**kw)
    kw = dict(hidden_sizes=(64, 64), value_hidden_sizes=(256, 256), lr=3e-4, gamma=0.99)
    return ppo.Config(num_epochs=4, num_minibatches=32, **kw) if name == "ppo" else ppo.a2c_config(**kw)


def _on_policy_train_config(name: str, preset: str) -> train_onpolicy.OnPolicyTrainConfig:
    T = train_onpolicy.OnPolicyTrainConfig
    if preset == "cheap":
        if name == "ppo":
            return T(total_env_steps=16_384, num_envs=16, rollout_length=32, eval_every=4096, num_eval_episodes=32,
                     eval_steps=50)
        return T(total_env_steps=24_576, num_envs=16, rollout_length=8, eval_every=6144, num_eval_episodes=32,
                 eval_steps=50)
    if preset == "tiny":
        return T(total_env_steps=1024, num_envs=8, rollout_length=16, eval_every=256, num_eval_episodes=2, eval_steps=50)
    rollout = 20 if name == "ppo" else 5
    return T(total_env_steps=50_000_000, num_envs=2048, rollout_length=rollout, eval_every=2_048_000,
             num_eval_episodes=10, eval_steps=1000)


def train_config(name: str, preset: str):
    """The train config (sizes and schedule) of algorithm `name` under `preset`; the loop's (off- or
    on-policy) defaults for an algorithm without presets of its own."""
    entry = algos.get(name)
    if preset not in PRESETS:
        raise ValueError(f"unknown preset {preset!r}; allowed: {', '.join(PRESETS)}")
    if entry.on_policy:
        return _on_policy_train_config(name if name in _TUNED else "ppo",
                                       "default" if preset in ("fast", "sample") else preset)
    if preset == "tiny":
        return OffPolicyTrainConfig(total_env_steps=1024, num_envs=8, updates_per_step=2, batch_size=64, buffer_size=4096,
                           learning_starts=256, eval_every=384, num_eval_episodes=2, eval_steps=50)
    if preset == "cheap":
        return OffPolicyTrainConfig(total_env_steps=6000, num_envs=4, updates_per_step=4, batch_size=64, buffer_size=10_000,
                           learning_starts=256, eval_every=1000, num_eval_episodes=16, eval_steps=50)
    if preset == "fast":
        return _fast_train_config(name)
    if preset == "sample":  # CrossQ's schedule: one env, one update per transition; 1000 random steps first
        return OffPolicyTrainConfig(total_env_steps=300_000, num_envs=1, updates_per_step=1, batch_size=256,
                                    buffer_size=1_000_000, learning_starts=1000, eval_every=10_000,
                                    num_eval_episodes=10, eval_steps=1000)
    # One GPU, wall-clock first. A small batch of environments is latency-bound on the GPU: a
    # step of 128 envs + 32 updates took 24 ms on an H100, a step of 1024 envs alone about as
    # long (benchmarks/seeds_per_gpu_h100.json, env_throughput_h100.json). So each step runs 1024
    # envs and 256 updates: the update-to-data ratio of Brax's walker2d SAC settings (32 updates
    # per 128 transitions), ~8x the transitions per step. Batch 512: a bigger minibatch costs
    # next to nothing there. An evaluation (10 x 1000 steps, ~14 s whatever the batch) every
    # 500k transitions per seed keeps it a small share of wall-clock.
    # SAC keeps 5M transitions per seed: with a 1M ring the buffer is overwritten every ~100 s at
    # this rate, and SAC's 8-minute run with 1M (H200) peaked at 4155 then fell to 3645 (one seed
    # collapsed; benchmarks/sac_walker2d_8min_h200.json); with 5M (H100) it reached 4586 in 474 s
    # (benchmarks/sac_walker2d_8min_h100.json). TD3 met its goal with 1M (td3_walker2d_8min_h100).
    buffer_size = 5_000_000 if name == "sac" else 1_000_000
    return OffPolicyTrainConfig(total_env_steps=5_000_000, num_envs=1024, updates_per_step=256, batch_size=512,
                       buffer_size=buffer_size, learning_starts=20_480, eval_every=500_000, num_eval_episodes=10,
                       eval_steps=1000)


def _fast_train_config(name: str) -> OffPolicyTrainConfig:
    """Few large updates per step of 1024 envs: FastTD3's 2 updates of batch 32,768, FastSAC's 8 of
    8,192. 5M transitions of replay per seed (FastTD3 keeps 10,240 steps of each of 1024 envs)."""
    updates, batch = (8, 8192) if name == "sac" else (2, 32_768)
    return OffPolicyTrainConfig(total_env_steps=5_000_000, num_envs=1024, updates_per_step=updates, batch_size=batch,
                       buffer_size=5_000_000, learning_starts=32_768, eval_every=250_000, num_eval_episodes=10,
                       eval_steps=1000)


def preset_env(preset: str) -> str:
    return "point_mass" if preset == "cheap" else "walker2d"
