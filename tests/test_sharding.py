"""Sharding over several devices (`jaxrl_cc.runs.sharding`, `--devices`, `--shard-envs`) on 4 simulated CPUs.

pytest has already imported jax with one CPU device, so the checks run in one subprocess
started with `XLA_FLAGS=--xla_force_host_platform_device_count=4` (this file run as a script);
it writes what it measured to a JSON file that the tests below read. Each check compiles a
different program, so the subprocess also turns off XLA:CPU's fusion emitters and parallel
codegen: on a single core that compiles these programs 2-4x faster. Both sides of every
comparison are compiled with the same flags, so the flags do not affect what is tested.

Exactness, as observed on CPU (experiments/bench_multi_gpu.py is also run here, on 1 and 4 devices):
* a sharded run of 4 seeds equals 4 separate unsharded runs bit for bit (each device runs
  one program, the same batch-1 computation a lone run does);
* it equals the *vmapped* run of the same 4 seeds on one device only to ~1e-6: that program
  is a different XLA computation (batched dots and reductions over 4 programs are fused and
  vectorized differently), so float32 rounding differs; the vmapped run differs from the
  separate runs by the same amount (see tests/test_train.py, which allows 1e-4);
* PPO with its environments sharded differs from the unsharded run by ~1e-6: the gradient is
  now a sum of four per-device partial sums plus an all-reduce, another summation order.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def _load_script(name: str):
    """experiments/NAME.py as a module (imported from its file: experiments/ is no package)."""
    import importlib.util

    spec = importlib.util.spec_from_file_location(f"experiments_{name}", os.path.join(ROOT, "experiments", f"{name}.py"))
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module
CHILD_FLAGS = ("--xla_force_host_platform_device_count=4 --xla_cpu_use_fusion_emitters=false "
               "--xla_cpu_parallel_codegen_split_count=1")


# --------------------------------------------------------------------------- the subprocess


def _max_diff(a, b) -> float:
    import jax
    import numpy as np

    diffs = [float(np.max(np.abs(np.asarray(x, np.float64) - np.asarray(y, np.float64))))
             for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(b)) if np.size(x)]
    return max(diffs)


def _placement_report(tree) -> list[dict]:
    """Per leaf: path, PartitionSpec, ids of the devices holding a shard, leading dims global / per shard."""
    import jax

    out = []
    for path, x in jax.tree_util.tree_flatten_with_path(tree)[0]:
        shards = x.addressable_shards
        out.append({"path": jax.tree_util.keystr(path), "spec": str(x.sharding.spec),
                    "devices": sorted(s.device.id for s in shards), "shape": list(x.shape),
                    "shard_shapes": sorted({tuple(s.data.shape) for s in shards}),
                    "replicated": bool(x.sharding.is_fully_replicated)})
    return out


def _seeds_check() -> dict:
    """SAC, 4 seeds sharded over 4 devices vs 4 separate runs (the vmapped run: `_cli_check`)."""
    import jax
    import numpy as np

    from jaxrl_cc.runs import runner, sharding
    from jaxrl_cc.algos import sac
    from jaxrl_cc.envs.point_mass import PointMass
    from jaxrl_cc.training.train import OffPolicyTrainConfig, make_train, state_axes

    tc = OffPolicyTrainConfig(total_env_steps=200, num_envs=4, updates_per_step=2, batch_size=16, buffer_size=256,
                     learning_starts=64, eval_every=64, num_eval_episodes=2, eval_steps=10)
    cfg = sac.Config(hidden_sizes=(8,))
    tr = make_train(sac, PointMass())
    keys = jax.random.split(jax.random.PRNGKey(1), 4)
    axes = state_axes(jax.eval_shape(lambda k: tr.init(k, cfg, tc), keys[0]))
    train = jax.vmap(lambda k: tr.train(k, cfg, tc), out_axes=(axes, 0))

    placement = sharding.Placement.programs(jax.devices(), 4)
    sharded = placement.jit(train, (placement.state(axes), placement.batch))(placement.put(keys, placement.batch))
    single = jax.jit(lambda k: tr.train(k, cfg, tc))
    separate = [single(k) for k in keys]
    jax.block_until_ready((sharded, separate))

    def program(tree, i):
        return jax.tree.map(lambda x, a: x if a is None else x[i], tree, axes, is_leaf=lambda a: a is None)

    per_seed = [program(sharded[0], i) for i in range(4)]
    losses = np.asarray(sharded[1]["critic_loss"])
    return {
        "sharded_vs_separate_state": max(_max_diff(per_seed[i], separate[i][0]) for i in range(4)),
        "sharded_vs_separate_metrics": max(_max_diff(jax.tree.map(lambda x: x[i], sharded[1]), separate[i][1])
                                           for i in range(4)),
        "seeds_differ": bool(all(not np.allclose(losses[0], losses[i]) for i in range(1, 4))),
        "placement": _placement_report(sharded[0]),
    }


def _envs_check() -> dict:
    """PPO, one seed: the environment axis sharded over 4 devices vs the same run on one device."""
    import jax

    from jaxrl_cc.runs import runner, sharding
    from jaxrl_cc.training import train_onpolicy
    from jaxrl_cc.training.train import state_axes
    from jaxrl_cc.algos import ppo
    from jaxrl_cc.envs.point_mass import PointMass

    cfg = ppo.Config(hidden_sizes=(8,), num_epochs=2, num_minibatches=2)
    tc = train_onpolicy.OnPolicyTrainConfig(total_env_steps=256, num_envs=8, rollout_length=16, eval_every=128,
                                    num_eval_episodes=2, eval_steps=10)
    tr = train_onpolicy.make_train(ppo, PointMass())
    keys = jax.random.split(jax.random.PRNGKey(2), 1)
    axes = state_axes(jax.eval_shape(lambda k: tr.init(k, cfg, tc), keys[0]))
    train = jax.vmap(lambda k: tr.train(k, cfg, tc), out_axes=(axes, 0))

    plain = jax.jit(train)(keys)
    placement = sharding.Placement.envs(jax.devices(), tc.num_envs)
    compiled = placement.jit(train, (placement.state(axes), placement.batch)).lower(
        placement.put(keys, placement.batch)).compile()
    sharded = compiled(placement.put(keys, placement.batch))
    jax.block_until_ready((plain, sharded))
    return {
        "state": _max_diff(sharded[0], plain[0]),
        "metrics": _max_diff(sharded[1], plain[1]),
        "all_reduces": compiled.as_text().count("all-reduce("),
        "env_placement": _placement_report(sharded[0].env_state),
        "agent_placement": _placement_report(sharded[0].agent),
    }


def _cli_check(out_dir: str) -> dict:
    """experiments/run.py --devices all (SAC, 4 seeds) against --devices 1, and the clear errors."""
    from jaxrl_cc.runs import folder as runs, runner

    run = _load_script("run")

    common = ["--algo", "sac", "--preset", "cheap", "--num-seeds", "4", "--total-env-steps", "384", "--num-envs", "4",
              "--updates-per-step", "1", "--batch-size", "32", "--buffer-size", "512", "--eval-every", "64",
              "--no-checkpoint"]
    out = {}
    for devices in ("1", "all"):
        summary = run.main([*common, "--devices", devices, "--run-dir", os.path.join(out_dir, f"sac-{devices}")])
        rows = runs.read_metrics(os.path.join(out_dir, f"sac-{devices}"))
        out[devices] = {k: summary[k] for k in ("num_devices", "sharded_axis", "state_devices", "final_eval_return")}
        out[devices]["rows"] = rows
    errors = {}
    for name, kwargs in {
        "programs": dict(algo="sac", preset="cheap", num_seeds=3, devices="all"),
        "sweep": dict(algo="sac", preset="cheap", num_seeds=1, sweep="actor_lr=1e-3,3e-4,1e-4", devices=4),
        "envs": dict(algo="ppo", preset="cheap", num_envs=6, shard_envs=True, devices="all"),
        "off_policy_envs": dict(algo="sac", preset="cheap", shard_envs=True, devices="all"),
        "too_many": dict(algo="sac", preset="cheap", devices=5),
    }.items():
        try:
            runner.run(run_dir=os.path.join(out_dir, "bad"), quiet=True, checkpoint=False, **kwargs)
            errors[name] = None
        except ValueError as err:
            errors[name] = str(err)
    out["errors"] = errors
    return out


def _multi_gpu_check(out_dir: str) -> dict:
    """jaxrl_cc.bench.multi_gpu (experiments/bench_multi_gpu.py) on 1 and 4 devices: same seeds, the scaling record."""
    from jaxrl_cc.bench import multi_gpu as bench_multi_gpu

    # the sizes of `_cli_check`'s runs: the same programs, read from the compilation cache
    args = bench_multi_gpu.Args(preset="cheap", num_seeds=4, device_counts=[1, 4], total_env_steps=384,
                                eval_every=64, num_envs=4, updates_per_step=1, batch_size=32, buffer_size=512,
                                run_root=os.path.join(out_dir, "multi"), out=os.path.join(out_dir, "multi.json"))
    return bench_multi_gpu.main(args, argv=[])


def _child(out_dir: str) -> None:
    import jax

    from jaxrl_cc.common._gc import fewer_collections

    result = {"num_devices": len(jax.devices()), "seconds": {}}
    for name, check in (("seeds", _seeds_check), ("envs", _envs_check), ("cli", lambda: _cli_check(out_dir)),
                        ("multi", lambda: _multi_gpu_check(out_dir))):
        t, cpu = time.perf_counter(), time.process_time()
        with fewer_collections():  # as the runner traces (jaxrl_cc/common/_gc.py)
            result[name] = check()
        result["seconds"][name] = {"wall": round(time.perf_counter() - t, 1), "cpu": round(time.process_time() - cpu, 1)}
    with open(os.path.join(out_dir, "result.json"), "w") as f:
        json.dump(result, f, indent=1, default=str)


if __name__ == "__main__":
    _child(sys.argv[1])
    sys.exit(0)


# --------------------------------------------------------------------------- the tests

import pytest  # noqa: E402


@pytest.fixture(scope="module")
def result(tmp_path_factory):
    out = tmp_path_factory.mktemp("sharding")
    env = dict(os.environ, XLA_FLAGS=f"{os.environ.get('XLA_FLAGS', '')} {CHILD_FLAGS}".strip())
    env["PYTHONPATH"] = os.pathsep.join([ROOT, env.get("PYTHONPATH", "")])
    proc = subprocess.run([sys.executable, os.path.abspath(__file__), str(out)], env=env, capture_output=True,
                          text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-4000:]
    with open(out / "result.json") as f:
        res = json.load(f)
    print("subprocess seconds per check:", res["seconds"])
    return res


def test_subprocess_sees_four_devices(result):
    assert result["num_devices"] == 4


def test_sharded_seeds_equal_separate_runs(result):
    r = result["seeds"]
    assert r["sharded_vs_separate_state"] <= 1e-6, r  # observed: 0.0 (bit for bit)
    assert r["sharded_vs_separate_metrics"] <= 1e-6, r
    assert r["seeds_differ"]  # independent seeds: no shared gradients or data


def test_sharded_train_state_lives_on_all_four_devices(result):
    leaves = result["seeds"]["placement"]
    assert len(leaves) > 10
    for leaf in leaves:
        assert leaf["devices"] == [0, 1, 2, 3], leaf
        if leaf["path"] == ".agent.step":  # the shared update counter (state_axes: unbatched)
            assert leaf["replicated"] and leaf["spec"] == "P()", leaf
        else:  # one program per device: each shard holds a quarter of the program axis
            assert leaf["spec"] == "P('programs',)", leaf
            assert leaf["shape"][0] == 4 and [s[0] for s in leaf["shard_shapes"]] == [1], leaf
    assert any(leaf["path"].startswith(".buffer.data") for leaf in leaves)


def test_sharded_ppo_envs_match_the_unsharded_run(result):
    r = result["envs"]
    assert r["state"] <= 1e-4 and r["metrics"] <= 1e-4, r
    assert r["all_reduces"] >= 1  # the gradient (and statistics) means cross devices
    for leaf in r["env_placement"]:
        assert leaf["spec"] == "P(None, 'envs')" and leaf["devices"] == [0, 1, 2, 3], leaf
        assert leaf["shape"][1] == 8 and [s[1] for s in leaf["shard_shapes"]] == [2], leaf
    for leaf in r["agent_placement"]:  # parameters, optimizer, statistics: one copy per device
        assert leaf["replicated"] and leaf["devices"] == [0, 1, 2, 3], leaf


def test_cli_devices_all_matches_the_vmapped_run_on_one_device(result):
    one, four = result["cli"]["1"], result["cli"]["all"]
    assert (one["num_devices"], one["sharded_axis"], one["state_devices"]) == (1, None, [0])
    assert (four["num_devices"], four["sharded_axis"], four["state_devices"]) == (4, "programs", [0, 1, 2, 3])
    assert len(one["rows"]) == len(four["rows"]) == 2 * 4  # 2 evaluations x 4 programs
    for a, b in zip(one["rows"], four["rows"]):
        assert a["program"] == b["program"] and a["env_steps"] == b["env_steps"]
        for k in ("eval_return", "critic_loss", "actor_loss", "alpha"):
            assert abs(a[k] - b[k]) <= 1e-4 * (1 + abs(a[k])), (k, a, b)  # observed <= 4e-6


@pytest.mark.parametrize("name, pattern", [
    ("programs", r"number of programs=3 \(num_seeds=3 x 1 sweep value\(s\)\) is not divisible by the 4 devices"
                 r".*allowed: a multiple of 4, or --devices in \{1, 3\}"),
    ("sweep", r"number of programs=3 \(num_seeds=1 x 3 sweep value\(s\)\)"),
    ("envs", r"num_envs=6 is not divisible by the 4 devices.*allowed: a multiple of 4"),
    ("off_policy_envs", r"--shard-envs applies to the on-policy algorithms \(ppo, a2c\), not sac"),
    ("too_many", r"devices=5 is invalid; allowed: 'all' or an int in 1..4"),
])
def test_clear_errors(result, name, pattern):
    import re

    assert result["cli"]["errors"][name] is not None and re.search(pattern, result["cli"]["errors"][name]), \
        result["cli"]["errors"][name]


def test_one_device_places_nothing():
    import jax

    from jaxrl_cc.runs import sharding

    placement = sharding.Placement.programs(sharding.resolve_devices(1), 3)  # any count on one device
    assert placement.mesh is None and placement.batch is None and placement.state({"x": 0}) is None
    assert sharding.resolve_devices("all") == jax.devices()
    assert sharding.Placement.envs(jax.devices()[:1], 6).num_devices == 1


# --------------------------------------------------------------------------- experiments/bench_seeds.py


def _bench_seeds():
    from jaxrl_cc.bench import seeds

    return seeds


def test_bench_seeds_records_oom_and_stops_the_sweep(tmp_path, monkeypatch):
    """No training: `runner.run` is replaced by a stand-in that runs out of memory at 4 seeds."""
    from jaxrl_cc.runs import runner

    bench = _bench_seeds()
    calls = []

    def fake_run(num_seeds, **kwargs):
        calls.append(num_seeds)
        assert kwargs["buffer_size"] == 4096  # the override reaches the runner
        if num_seeds >= 4:
            raise RuntimeError("RESOURCE_EXHAUSTED: Out of memory while trying to allocate 123 bytes")
        return {"compile_and_warmup_s": 1.0, "train_s": 2.0, "env_steps_per_program": 100,
                "env_steps_per_s_total": 50.0 * num_seeds, "updates_per_s_per_program": 7.0,
                "final_eval_return_mean": -1.0}

    monkeypatch.setattr(runner, "run", fake_run)
    out = tmp_path / "seeds.json"
    bench.main(bench.Args(algos=["sac"], num_seeds=[8, 1, 4, 2], preset="cheap", isolate=False, out=str(out),
                          buffer_size=4096))
    assert calls == [1, 2, 4]  # ascending, and nothing after the first OOM
    data = json.loads(out.read_text())
    assert [r["status"] for r in data["results"]] == ["ok", "ok", "oom"]
    assert "RESOURCE_EXHAUSTED" in data["results"][2]["error"]
    assert data["results"][1]["env_steps_per_s_per_seed"] == 50.0
    assert {"command", "device", "packages", "args"} <= set(data) and data["packages"]["jax"]


def test_bench_seeds_isolated_parent_reads_the_device_from_its_children(tmp_path, monkeypatch):
    """With --isolate the parent starts no backend (on a GPU it would hold the memory its children measure)."""
    import jax

    bench = _bench_seeds()
    seen = []
    monkeypatch.setenv("JAXRL_CC_GIT_COMMIT", "test")  # the record's commit without `git`: subprocess.run is faked

    def fake_child(argv, **kwargs):
        out, n = argv[argv.index("--out") + 1], int(argv[argv.index("--num-seeds") + 1])
        seen.append(n)
        entry = {"algo": "sac", "num_seeds": n, "status": "ok", "memory": {}, "compile_and_warmup_s": 1.0,
                 "env_steps_per_s_total": 10.0 * n, "updates_per_s_per_program": 3.0}
        with open(out, "w") as f:
            json.dump({"device": "gpu:Fake Card", "results": [entry]}, f)
        return subprocess.CompletedProcess(argv, 0, "", "")

    def no_devices(*a, **k):
        raise AssertionError("the parent started a backend")

    monkeypatch.setattr(bench.subprocess, "run", fake_child)
    monkeypatch.setattr(jax, "devices", no_devices)
    out = tmp_path / "seeds.json"
    bench.main(bench.Args(algos=["sac"], num_seeds=[2, 1], preset="cheap", isolate=True, out=str(out)))
    data = json.loads(out.read_text())
    assert seen == [1, 2] and data["device"] == "gpu:Fake Card"
    assert [r["num_seeds"] for r in data["results"]] == [1, 2] and all("device" not in r for r in data["results"])


@pytest.mark.slow
def test_bench_seeds_smoke_on_point_mass(tmp_path):
    bench = _bench_seeds()
    out = tmp_path / "seeds.json"
    bench.main(bench.Args(algos=["sac"], num_seeds=[1, 2], preset="cheap", total_env_steps=1256, eval_every=500,
                          isolate=False, out=str(out)))
    data = json.loads(out.read_text())
    assert [(r["num_seeds"], r["status"]) for r in data["results"]] == [(1, "ok"), (2, "ok")]
    for r in data["results"]:
        assert r["env_steps_per_s_total"] > 0 and r["compile_and_warmup_s"] > 0 and r["env_steps_per_program"] == 1256
        assert r["env_steps_per_s_total_last_chunk"] > 0  # two evaluation periods: the last one timed alone


def test_bench_multi_gpu_on_four_devices_matches_one_device(result):
    one, four = result["multi"]["entries"]
    assert (one["devices"], four["devices"]) == (1, 4)
    assert one["state_devices"] == [0] and four["state_devices"] == [0, 1, 2, 3]
    assert one["scaling_efficiency"] == 1.0 and four["scaling_efficiency"] > 0
    assert four["curve_env_steps"] == one["curve_env_steps"] and len(one["curve_env_steps"]) == 2
    # same seeds; only float rounding differs (another partitioning), grown over 32 updates
    assert four["max_rel_eval_return_diff_vs_1"] < 1e-3, four["max_abs_eval_return_diff_vs_1"]


def test_bench_multi_gpu_device_counts_and_scaling_by_hand():
    from jaxrl_cc.bench import multi_gpu as b

    assert b.device_counts(None, 8, 8) == [1, 2, 4, 8] and b.device_counts(None, 3, 4) == [1, 2]
    with pytest.raises(ValueError, match="--num-seeds 6 is not a multiple of the device count 4"):
        b.device_counts([1, 4], 8, 6)
    with pytest.raises(ValueError, match="--device-counts 8: this host has 2 device"):
        b.device_counts([8], 2, 8)
    entries = b.scaling([{"devices": 1, "env_steps_per_s_total": 100.0, "curve_eval_return": [[1.0, 2.0]]},
                         {"devices": 4, "env_steps_per_s_total": 300.0, "curve_eval_return": [[1.0, 2.5]]}])
    assert entries[1]["speedup_vs_1"] == 3.0 and entries[1]["scaling_efficiency"] == 0.75
    assert entries[1]["max_abs_eval_return_diff_vs_1"] == 0.5 and entries[1]["max_rel_eval_return_diff_vs_1"] == 0.5 / 3
