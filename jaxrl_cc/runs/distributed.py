"""One run over several processes: JAX's multi-controller runtime (`jax.distributed`).

    python experiments/run.py ... --devices all --coordinator HOST0:PORT --num-processes N --process-id I
    python experiments/run.py ... --devices all --coordinator auto      # SLURM, Open MPI: from the environment

Every process (one per host, usually) runs the same program. `initialize` joins them (before any
array exists); `jax.devices()` then lists every process's devices and `jax.local_devices()` this
process's own. The runner builds one global mesh over all of them and shards the program axis
(sweep values x seeds) over it (`jaxrl_cc.runs.sharding`); the programs never read each other's data, so
the training step needs no communication between processes. What crosses processes is the host
loop's:

* each process builds only its own shards of the host-made inputs (keys, swept configs):
  `global_array` (`jax.make_array_from_callback`); the train state is made on the devices by the
  jitted init, each device its own programs;
* metrics and evaluation results are gathered to every process with
  `multihost_utils.process_allgather` (`fetch`), so that every process takes the same decisions
  (NaN checks, stop rules at a return);
* a decision read from a process's own clock (the time budget, `stop_at_wall_s`) is process 0's,
  broadcast to the others (`from_primary`);
* only process 0 writes the run folder's files and prints (`is_primary`); checkpoints are written by
  every process, each its own shards (`jaxrl_cc.runs.checkpoint`).

With one process (no `--coordinator`) none of this runs: `fetch` is `jax.device_get`, and the
runner is the one-process program it always was.
"""

from __future__ import annotations

import re
from typing import Any

import jax
import numpy as np

AUTO = "auto"
_HOST_PORT = re.compile(r"^(\[[0-9A-Fa-f:.]+\]|[A-Za-z0-9_.-]+):(\d{1,5})$")


def _positive_int(value: Any) -> bool:
    return not isinstance(value, bool) and isinstance(value, (int, np.integer)) and value >= 1


def check(coordinator: str | None, num_processes: int | None, process_id: int | None) -> None:
    """Raise a `ValueError` naming the parameter, its value and what is allowed.

    `coordinator` None: one process (the other two must be unset). `"auto"`: jax reads the
    coordinator, the process count and this process's id from the cluster's environment (SLURM,
    Open MPI, ...); the two may still be given. `"HOST:PORT"`: both are required.
    """
    if coordinator is None:
        for name, value in (("num_processes", num_processes), ("process_id", process_id)):
            if value is not None:
                raise ValueError(f"{name}={value!r} needs --coordinator; allowed: --coordinator HOST:PORT "
                                 f"(process 0's host, a free port) or --coordinator auto (SLURM, Open MPI)")
        return
    if not isinstance(coordinator, str) or (coordinator != AUTO and not _valid_address(coordinator)):
        raise ValueError(f"coordinator={coordinator!r} is invalid; allowed: HOST:PORT (process 0's host and a "
                         f"port in 1..65535, e.g. localhost:12355 or node001:12355) or '{AUTO}'")
    if coordinator != AUTO and (num_processes is None or process_id is None):
        raise ValueError(f"--coordinator {coordinator} needs --num-processes N and --process-id I "
                         f"(or --coordinator {AUTO} to read them from the cluster's environment)")
    if num_processes is not None and not _positive_int(num_processes):
        raise ValueError(f"num_processes={num_processes!r} is invalid; allowed: a positive int")
    if process_id is not None:
        top = f"{num_processes - 1} (--num-processes {num_processes})" if num_processes is not None else "N-1"
        if isinstance(process_id, bool) or not isinstance(process_id, (int, np.integer)) or process_id < 0 \
                or (num_processes is not None and process_id >= num_processes):
            raise ValueError(f"process_id={process_id!r} is invalid; allowed: an int in 0..{top}")


def _valid_address(address: str) -> bool:
    m = _HOST_PORT.match(address)
    return m is not None and 1 <= int(m.group(2)) <= 65535


def initialize(coordinator: str | None, num_processes: int | None = None, process_id: int | None = None) -> bool:
    """Join the processes of one run (`jax.distributed.initialize`); True if this process is part of one.

    No-op with `coordinator` None (one process), or when this process already joined the same run
    (a second run in the same processes). Must come before any jax array exists. On the CPU the
    processes' collectives go over gloo (TCP; JAX's default where it has one)."""
    check(coordinator, num_processes, process_id)
    if coordinator is None:
        return jax.distributed.is_initialized()
    if jax.distributed.is_initialized():
        if (num_processes, process_id) not in ((None, None), (jax.process_count(), jax.process_index())):
            raise ValueError(f"process_id={process_id!r}, num_processes={num_processes!r}: this process already "
                             f"joined a run as process {jax.process_index()} of {jax.process_count()}")
        return True
    if jax.config.jax_cpu_collectives_implementation is None:
        jax.config.update("jax_cpu_collectives_implementation", "gloo")
    address = None if coordinator == AUTO else coordinator
    try:
        jax.distributed.initialize(coordinator_address=address, num_processes=num_processes, process_id=process_id)
    except (RuntimeError, ValueError) as err:
        where = "from the cluster's environment" if address is None else f"at {address}"
        raise ValueError(f"--coordinator {coordinator}: joining the processes {where} failed ({err})") from None
    return True


def is_multi_process() -> bool:
    return jax.process_count() > 1


def is_primary() -> bool:
    """Process 0: the one that writes the run folder's files and prints."""
    return jax.process_index() == 0


def _is_global(x: Any) -> bool:
    return isinstance(x, jax.Array) and not x.is_fully_addressable


def fetch(tree: Any) -> Any:
    """`jax.device_get(tree)`, with the arrays other processes hold shards of gathered into every
    process (`process_allgather`, tiled: the global shape) as numpy arrays."""
    if not is_multi_process():
        return jax.device_get(tree)
    from jax.experimental import multihost_utils

    return jax.tree.map(lambda x: multihost_utils.process_allgather(x, tiled=True) if _is_global(x)
                        else jax.device_get(x), tree)


def global_array(x: Any, sharding: jax.sharding.Sharding) -> jax.Array:
    """`x` (the same host value in every process, or an array already placed with `sharding`) as a
    global array with `sharding`: this process fills only the shards of its own devices."""
    if isinstance(x, jax.Array) and x.sharding == sharding:
        return x
    host = np.asarray(x)
    return jax.make_array_from_callback(host.shape, sharding, lambda index: host[index])


def from_primary(value: int) -> int:
    """Process 0's `value` in every process (an int: e.g. which stop rule fired)."""
    if not is_multi_process():
        return value
    from jax.experimental import multihost_utils

    return int(multihost_utils.broadcast_one_to_all(np.int32(value)))
