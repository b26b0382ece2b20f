"""The persistent compilation cache a run uses by default: where it lives, and that a second
process loads the programs the first one compiled (the resume test's fresh process shows the latter)."""

import os

import pytest
import tyro

from jaxrl_cc.runs import compile_cache
from jaxrl_cc.runs.spec import RunSpec


def test_the_cache_folder_follows_jax_then_our_variable_then_the_user_cache():
    choose = compile_cache.choose_dir
    home = os.path.expanduser("~")
    assert choose(True, {}, None) == os.path.join(home, ".cache", "jaxrl_cc", "xla")
    assert choose(True, {"XDG_CACHE_HOME": "/x"}, "") == "/x/jaxrl_cc/xla"
    assert choose(True, {compile_cache.ENV_VAR: "~/cc"}, None) == os.path.join(home, "cc")
    assert choose(True, {compile_cache.ENV_VAR: "OFF"}, None) is None
    assert choose(False, {}, None) is None  # --no-compile-cache
    # JAX's own setting is never overridden, whatever ours say
    for enabled, environ in [(True, {compile_cache.ENV_VAR: "/ours"}), (False, {}), (True, {compile_cache.ENV_VAR: "off"})]:
        assert choose(enabled, environ, "/jax_dir") == "/jax_dir"


def test_the_cli_turns_it_off_by_name():
    assert RunSpec().compile_cache is True
    assert tyro.cli(RunSpec, args=["--no-compile-cache"]).compile_cache is False


def test_enable_points_jax_at_the_folder_and_stats_count_events(tmp_path, monkeypatch):
    import jax

    before = jax.config.jax_compilation_cache_dir  # the suite's own folder (tests/conftest.py)
    monkeypatch.setenv(compile_cache.ENV_VAR, str(tmp_path / "cc"))
    try:
        jax.config.update("jax_compilation_cache_dir", None)
        assert compile_cache.enable() == str(tmp_path / "cc") and (tmp_path / "cc").is_dir()
        assert jax.config.jax_compilation_cache_dir == str(tmp_path / "cc")
        monkeypatch.setenv(compile_cache.ENV_VAR, str(tmp_path / "other"))
        assert compile_cache.enable() == str(tmp_path / "cc")  # a folder JAX was given stays
    finally:
        jax.config.update("jax_compilation_cache_dir", before)
    stats = compile_cache.CacheStats("d").listen()
    try:
        jax.monitoring.record_event("/jax/compilation_cache/cache_hits")
        jax.monitoring.record_event("/jax/compilation_cache/cache_misses")
        jax.monitoring.record_event("/jax/compilation_cache/cache_hits")
    finally:
        stats.stop()
    jax.monitoring.record_event("/jax/compilation_cache/cache_hits")  # after stop: not counted
    assert stats.record() == {"dir": "d", "hits": 2, "misses": 1}


