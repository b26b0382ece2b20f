"""The persistent XLA compilation cache a training run uses by default.

A run's programs (reset, warm-up, training chunk, evaluation) take most of a cold start to
compile. XLA's persistent cache stores every compiled program on disk, keyed by the program, the
device and the jax/jaxlib versions, so a second run of the same configuration loads its programs
instead of compiling them.

Where the cache lives, first match wins:

1. `JAX_COMPILATION_CACHE_DIR` (or `jax.config.jax_compilation_cache_dir`) when already set: JAX's own
   setting is kept as it is;
2. `JAXRL_CC_COMPILE_CACHE=DIR`: that folder; `JAXRL_CC_COMPILE_CACHE=off` turns the cache off;
3. `$XDG_CACHE_HOME/jaxrl_cc/xla`, or `~/.cache/jaxrl_cc/xla`.

`--no-compile-cache` (`RunSpec.compile_cache=False`) turns it off for one run. Delete the folder
to empty it. `CacheStats` counts, through `jax.monitoring`, how many of the programs compiled while
it listens were read from the cache; `summary.json` records it as `compile_cache`.
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from dataclasses import dataclass

import jax

ENV_VAR = "JAXRL_CC_COMPILE_CACHE"
OFF = "off"
# events jax.monitoring records for each program that goes through the persistent cache
_HIT, _MISS = "/jax/compilation_cache/cache_hits", "/jax/compilation_cache/cache_misses"


def user_cache_dir(environ: Mapping[str, str]) -> str:
    """The default folder: `$XDG_CACHE_HOME/jaxrl_cc/xla`, or `~/.cache/jaxrl_cc/xla`."""
    base = environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return os.path.join(base, "jaxrl_cc", "xla")


def choose_dir(enabled: bool, environ: Mapping[str, str], jax_dir: str | None) -> str | None:
    """The cache folder a run uses (None: no cache), by the rules in this module's docstring.

    Pure: `environ` is the process environment and `jax_dir` JAX's current
    `jax_compilation_cache_dir` ("" or None when unset).
    """
    if jax_dir:
        return jax_dir
    if not enabled:
        return None
    chosen = environ.get(ENV_VAR, "").strip()
    if chosen.lower() == OFF:
        return None
    return os.path.expanduser(chosen) if chosen else user_cache_dir(environ)


def enable(enabled: bool = True) -> str | None:
    """Point JAX's persistent compilation cache at `choose_dir(...)`; return the folder (None: off).

    Call it before the first program compiles. A folder JAX was already given is left alone."""
    jax_dir = jax.config.jax_compilation_cache_dir
    path = choose_dir(enabled, os.environ, jax_dir)
    if path and path != jax_dir:
        os.makedirs(path, exist_ok=True)
        jax.config.update("jax_compilation_cache_dir", path)
    return path


@dataclass
class CacheStats:
    """Counts the persistent-cache hits and misses of the programs compiled while registered.

    `stats = CacheStats(dir).listen()` ... `stats.record()` -> {"dir", "hits", "misses"}."""

    dir: str | None
    hits: int = 0
    misses: int = 0

    def _on_event(self, event: str, **kwargs) -> None:
        if event == _HIT:
            self.hits += 1
        elif event == _MISS:
            self.misses += 1

    def listen(self) -> CacheStats:
        jax.monitoring.register_event_listener(self._on_event)
        return self

    def stop(self) -> None:
        jax.monitoring.unregister_event_listener(self._on_event)

    def record(self) -> dict:
        return {"dir": self.dir, "hits": self.hits, "misses": self.misses}


class CompileCount:
    """Counts the XLA compilations of this process while entered (`jax.monitoring`'s backend-compile
    events), for the training loop to show that nothing recompiles between chunks; the listener is
    removed on exit, so importing jaxrl_cc leaves jax's listeners as they were.

        with CompileCount() as compiles:
            ...
            compiles.count   # compilations so far
    """

    EVENT = "/jax/core/compile/backend_compile_duration"

    def __init__(self) -> None:
        self.count = 0

    def _on_duration(self, event: str, duration: float, **kwargs) -> None:
        if event == self.EVENT:
            self.count += 1

    def __enter__(self) -> CompileCount:
        jax.monitoring.register_event_duration_secs_listener(self._on_duration)
        return self

    def __exit__(self, *exc) -> None:
        jax.monitoring.unregister_event_duration_listener(self._on_duration)
