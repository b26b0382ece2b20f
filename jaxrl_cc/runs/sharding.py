"""Placing vmapped training programs on several devices with `jax.sharding`.

Two placements, each a 1-D `Mesh` over the chosen devices:

* **programs** (`Placement.programs`): the leading axis of the vmapped train state (sweep
  values x seeds, see `jaxrl_cc.training.train.state_axes`) is split over the devices with
  `NamedSharding(mesh, P("programs"))`; the one unbatched leaf (the shared update counter,
  axis None) is replicated. The programs never read each other's data, so when `jax.jit`
  partitions the vmapped program along that axis (GSPMD propagates the input and output
  shardings through it) every device runs its own programs and no collective is needed.
  Seeds stay independent: no gradient is averaged across programs. The number of programs
  must be divisible by the number of devices.

* **envs** (`Placement.envs`, PPO/A2C): for one large run, the *environment* axis B of
  `TrainState.env_state` (leaves `[programs, B, ...]`) is split over the devices with
  `P(None, "envs")`, and everything else (parameters, optimizer state, observation
  statistics, keys) is replicated. Each device steps B / D environments. The PPO loss is a
  mean over a minibatch of the global `[T * B]` rollout, so under GSPMD the gradient of the
  replicated parameters is the gradient of that *global* mean: XLA computes each device's
  partial sum and inserts an all-reduce, which is exactly data parallelism with gradients
  averaged across devices (the `pmean` a hand-written `shard_map` would do), and every
  device then takes the same optimizer step, so the replicas never drift. The minibatch
  shuffle is a permutation of the global batch, a gather XLA implements with collectives
  over the (small: T * B * (obs + act + 4) floats) rollout. The result equals the unsharded
  run up to the order of floating-point sums. `num_envs` must be divisible by the number of
  devices.

With one device (`--devices 1`, the default) `Placement.single()` places nothing and the
runner compiles exactly the programs it did before. Across several processes (`jaxrl_cc.runs.distributed`)
the mesh spans every process's devices (`--devices all`), and `put` builds each process's own
shards only. Random numbers do not depend on the
placement (`jax_threefry_partitionable`, on by default since JAX 0.5), so a sharded run draws
the same keys as an unsharded one.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import jax
import numpy as np
from jax.sharding import Mesh, NamedSharding, Sharding
from jax.sharding import PartitionSpec as P

from jaxrl_cc.runs import distributed

PROGRAMS = "programs"
ENVS = "envs"


def resolve_devices(devices: int | str = 1) -> list[jax.Device]:
    """`"all"` -> every device of `jax.devices()`; an int N (or its string) -> the first N of them.

    Across several processes a run spans every process's devices: only 'all' (or their number)."""
    available = jax.devices()
    k = len(available)
    allowed = f"allowed: 'all' or an int in 1..{k} (this process sees {k} {available[0].platform} device(s))"
    if distributed.is_multi_process():
        allowed = (f"allowed: 'all' or {k} (a run over {jax.process_count()} processes spans every process's "
                   f"devices: {k} {available[0].platform} device(s))")
    if isinstance(devices, str):
        if devices.strip().lower() == "all":
            return list(available)
        try:
            devices = int(devices)
        except ValueError:
            raise ValueError(f"devices={devices!r} is invalid; {allowed}") from None
    if isinstance(devices, bool) or not isinstance(devices, (int, np.integer)) or not 1 <= devices <= k \
            or (distributed.is_multi_process() and devices != k):
        raise ValueError(f"devices={devices!r} is invalid; {allowed}")
    return list(available[: int(devices)])


def _divisors(n: int, at_most: int) -> list[int]:
    return [d for d in range(1, min(n, at_most) + 1) if n % d == 0]


def check_divisible(count: int, num_devices: int, what: str, detail: str = "") -> None:
    """Raise `ValueError` unless `count` (the size of the sharded axis) splits evenly over the devices."""
    if count % num_devices:
        raise ValueError(
            f"{what}={count}{f' ({detail})' if detail else ''} is not divisible by the {num_devices} devices "
            f"it is sharded over; allowed: a multiple of {num_devices}, or --devices in "
            f"{{{', '.join(str(d) for d in _divisors(count, num_devices))}}}"
        )


@dataclasses.dataclass(frozen=True)
class Placement:
    """Where the runner puts a batch of programs: nothing (one device), programs, or envs."""

    mesh: Mesh | None
    axis: str | None  # PROGRAMS, ENVS or None

    @staticmethod
    def single() -> Placement:
        return Placement(None, None)

    @staticmethod
    def programs(devices: list[jax.Device], num_programs: int, detail: str = "") -> Placement:
        """Split the program axis over `devices`; `num_programs` must be divisible by their number."""
        if len(devices) == 1:
            return Placement.single()
        check_divisible(num_programs, len(devices), "number of programs", detail)
        return Placement(Mesh(np.asarray(devices), (PROGRAMS,)), PROGRAMS)

    @staticmethod
    def envs(devices: list[jax.Device], num_envs: int) -> Placement:
        """Split every program's environment axis over `devices` (a 1-device mesh is still built)."""
        check_divisible(num_envs, len(devices), "num_envs")
        return Placement(Mesh(np.asarray(devices), (ENVS,)), ENVS)

    @property
    def num_devices(self) -> int:
        return 1 if self.mesh is None else int(self.mesh.devices.size)

    def _named(self, spec: P) -> NamedSharding:
        return NamedSharding(self.mesh, spec)

    @property
    def batch(self) -> NamedSharding | None:
        """Sharding of arrays with a leading program axis (keys, swept configs, metrics, eval results)."""
        if self.mesh is None:
            return None
        return self._named(P(PROGRAMS) if self.axis == PROGRAMS else P())

    def state(self, axes: Any) -> Any:
        """Shardings of a vmapped TrainState, given its vmap axes (`train.state_axes`: 0 or None per leaf).

        programs: leaves batched over programs (axis 0) are split along it, the unbatched counter
        is replicated. envs: `env_state` leaves (`[programs, B, ...]`) are split along B, the rest
        is replicated.
        """
        if self.mesh is None:
            return None
        if self.axis == PROGRAMS:
            return jax.tree.map(lambda a: self._named(P() if a is None else P(PROGRAMS)), axes,
                                is_leaf=lambda a: a is None)
        replicated = jax.tree.map(lambda _: self._named(P()), axes, is_leaf=lambda a: a is None)
        return replicated.replace(env_state=jax.tree.map(lambda _: self._named(P(None, ENVS)), axes.env_state))

    def put(self, tree: Any, shardings: Any) -> Any:
        """`jax.device_put(tree, shardings)`, or `tree` unchanged when nothing is placed. Over several
        processes each leaf (the same host value in every process) becomes a global array of which
        this process fills only its own shards (`distributed.global_array`)."""
        if self.mesh is None or shardings is None:
            return tree
        if not self.mesh.is_multi_process:
            return jax.device_put(tree, shardings)
        return jax.tree.map(lambda s, sub: jax.tree.map(lambda x: distributed.global_array(x, s), sub),
                            shardings, tree, is_leaf=lambda s: isinstance(s, Sharding))

    def jit(self, fn: Any, out_shardings: Any = None, **kwargs: Any) -> Any:
        """`jax.jit(fn, **kwargs)`, with `out_shardings` when something is placed.

        The inputs carry their own shardings (`put`); fixing the outputs to the same ones keeps
        the placement stable from call to call, so donated buffers are reused in place.
        """
        if self.mesh is not None and out_shardings is not None:
            kwargs["out_shardings"] = out_shardings
        return jax.jit(fn, **kwargs)

    def describe(self) -> str:
        if self.mesh is None:
            return "1 device"
        kinds = sorted({d.device_kind for d in self.mesh.devices.flat})
        processes = f" of {jax.process_count()} processes" if self.mesh.is_multi_process else ""
        return f"{self.num_devices} devices{processes} ({', '.join(kinds)}), sharded over {self.axis}"


def devices_of(tree: Any) -> list[int]:
    """Sorted ids of the devices that hold a shard of any array in `tree` (every process's)."""
    return sorted({d.id for x in jax.tree.leaves(tree) if isinstance(x, jax.Array) for d in x.sharding.device_set})
