"""jaxrl_cc: purely functional TD3, SAC and PPO on MuJoCo MJX Walker2d (see README.md)."""

from jaxrl_cc.common import _xla_cpu

_xla_cpu.apply()  # before any jax array exists: a CPU deadlock of jaxlib < 0.11 (see _xla_cpu)
