"""jaxrl_cc.bench.ablation (experiments/ablation_td3.py): the variants' configs, the common-step comparison, the report, the deadline."""

import json
import os
import subprocess
import sys
import time

import numpy as np
import pytest

from jaxrl_cc.bench import ablation as ablation_td3


def _variant(steps, returns, final_steps=None):
    r = np.asarray(returns, float)
    return {"curve_env_steps": steps, "curve_eval_return": r.tolist(), "mean": float(r[-1].mean()),
            "env_steps": final_steps or steps[-1], "wall_s": 10.0}


def test_return_at_interpolates_each_seed_and_common_steps_is_the_least_reached():
    v = _variant([100, 300], [[0.0, 10.0], [200.0, 50.0]])
    np.testing.assert_allclose(ablation_td3.return_at(v, 200), [100.0, 30.0])  # halfway, per seed
    np.testing.assert_allclose(ablation_td3.return_at(v, 300), [200.0, 50.0])
    result = {"variants": {"TD3": v, "DDPG (all three off)": _variant([100, 200], [[1.0, 2.0], [3.0, 4.0]])}}
    assert ablation_td3.at_common_steps(result) == 200
    assert ablation_td3.at_common_steps({"variants": {}}) is None


def test_report_table_compares_every_variant_to_td3_at_the_common_steps(tmp_path):
    result = {"device": "cpu:cpu", "command": "cmd", "variants": {
        "TD3": _variant([100, 300], [[0.0, 10.0], [200.0, 50.0]]),
        "TD3 - twin critics": _variant([100, 200], [[10.0, 10.0], [30.0, 50.0]])}}
    out = str(tmp_path / "abl")
    ablation_td3._write(out, result)
    js = json.load(open(out + ".json"))
    assert js["common_env_steps"] == 200
    assert js["variants"]["TD3"]["at_common_steps"]["mean"] == pytest.approx(65.0)  # (100 + 30) / 2
    assert js["variants"]["TD3 - twin critics"]["at_common_steps"]["mean"] == pytest.approx(40.0)
    table = open(out + ".md").read()
    assert "| TD3 - twin critics | 40 |" in table and "| -25 [" in table
    vs = js["variants"]["TD3 - twin critics"]["at_common_steps"]["vs_baseline"]
    # seeds [30, 50] against TD3's [100, 30]: pairs 30<100, 30=30 (a half), 50<100, 50>30
    assert vs["difference"] == pytest.approx(-25.0) and vs["p_better"] == pytest.approx(1.5 / 4)
    assert vs["ci95"][0] <= -25.0 <= vs["ci95"][1] and "vs_baseline" not in js["variants"]["TD3"]["at_common_steps"]
    assert os.path.getsize(out + ".png") > 1000


def test_ddpg_variant_switches_off_all_three_fixes_and_td3_none():
    from jaxrl_cc.training import presets

    base = presets.algo_config("td3", "cheap")
    ddpg = base.replace(**ablation_td3.VARIANTS["DDPG (all three off)"])
    assert (ddpg.twin_critics, ddpg.policy_delay, ddpg.target_noise) == (False, 1, 0.0)
    assert base.replace(**ablation_td3.VARIANTS["TD3"]) == base and base.twin_critics and base.policy_delay == 2
    with pytest.raises(ValueError, match="--variants .*allowed: td3, no_twin"):
        ablation_td3.main(ablation_td3.Args(variants=["no_such"]))


def test_wait_all_stops_what_runs_past_the_deadline_and_keeps_the_rest():
    def spawn(code):
        return subprocess.Popen([sys.executable, "-c", code])

    t0 = time.monotonic()
    procs = [("ok", spawn("pass")), ("bad", spawn("raise SystemExit(3)")),
             ("slow", spawn("import time; time.sleep(60)"))]
    failed, stopped = ablation_td3.wait_all(procs, deadline_s=3.0, t0=t0, grace_s=2.0)
    assert failed == ["bad"] and stopped == ["slow"]
    assert time.monotonic() - t0 < 30 and procs[2][1].poll() is not None
    assert ablation_td3.wait_all([("ok", spawn("pass"))], None, time.monotonic()) == ([], [])


def test_turns_order_processes_by_index_whatever_order_they_start_in(tmp_path):
    turns, log = ablation_td3.Turns(str(tmp_path / "turns"), poll_s=0.05), tmp_path / "order.txt"
    code = ("import sys; from jaxrl_cc.bench import processes as a; k = int(sys.argv[1]); "
            "t = a.Turns({path!r}, poll_s=0.05); t.wait('train', k); open({log!r}, 'a').write(str(k)); "
            "t.done('train', k)").format(path=turns.path, log=str(log))
    procs = [subprocess.Popen([sys.executable, "-c", code, str(k)]) for k in (2, 1, 0)]
    assert [p.wait(timeout=60) for p in procs] == [0, 0, 0]
    assert log.read_text() == "012"
    # a turn passed on by someone else (the parent, for a child that died) lets the next one go
    turns.done_all(0)
    assert turns.wait("compile", 1) < 1.0 and turns.wait("train", 1) < 1.0


def test_jobs_fuse_only_variants_of_the_same_structure():
    every = ["td3", "ddpg", "no_twin", "no_smoothing", "no_delay"]
    assert ablation_td3.jobs(every, fuse=True) == [(["td3", "no_smoothing"], "target_noise=0.2,0.0"), (["ddpg"], None),
                                                   (["no_twin"], None), (["no_delay"], None)]
    assert ablation_td3.jobs(every, fuse=False) == [([v], None) for v in every]
    assert ablation_td3.jobs(["no_smoothing", "ddpg", "td3"], fuse=True) == [(["no_smoothing", "td3"],
                                                                             "target_noise=0.0,0.2"), (["ddpg"], None)]


@pytest.mark.slow  # two training processes on PointMass (~19 s on a 2-core CPU): the GPU ablation's harness
def test_parallel_cheap_ablation_end_to_end(tmp_path):
    """Three variants as two processes on PointMass (TD3 and no-smoothing fused into one program):
    the children's command lines, their JSONs, the merge."""
    out = str(tmp_path / "abl")
    args = ablation_td3.Args(num_seeds=2, budget_s=30.0, total_env_steps=656, preset="cheap", eval_every=200,
                             out=out, run_root=str(tmp_path / "runs"), variants=["td3", "no_smoothing", "ddpg"],
                             parallel=True, deadline_s=400.0)
    result = ablation_td3.main(args)
    assert list(result["variants"]) == ["TD3", "TD3 - target smoothing", "DDPG (all three off)"]
    assert "stopped_at_deadline" not in result
    td3_, smooth = result["variants"]["TD3"], result["variants"]["TD3 - target smoothing"]
    # one program of 2 values x 2 seeds, split back per variant, the same seeds in both halves
    assert td3_["fused_with"] == ["TD3 - target smoothing"] and smooth["fused_with"] == ["TD3"]
    assert td3_["programs"] == ["seed=0,target_noise=0.2", "seed=1,target_noise=0.2"]
    assert smooth["programs"] == ["seed=0,target_noise=0", "seed=1,target_noise=0"]
    assert td3_["train_start_unix"] == smooth["train_start_unix"] and td3_["env_steps"] == smooth["env_steps"]
    assert np.asarray(td3_["curve_eval_return"]).shape == np.asarray(smooth["curve_eval_return"]).shape == (
        len(td3_["curve_env_steps"]), 2)
    assert td3_["final_return_per_seed"] != smooth["final_return_per_seed"]  # the noise scale matters
    assert "TD3 and TD3 - target smoothing" in open(out + ".md").read()
    ddpg = result["variants"]["DDPG (all three off)"]
    assert ddpg["change"] == {"twin_critics": False, "policy_delay": 1, "target_noise": 0.0}
    assert len(ddpg["final_return_per_seed"]) == 2 and ddpg["env_steps"] == ddpg["curve_env_steps"][-1] > 0
    # one at a time, in the order asked: DDPG trained only once TD3 had finished
    assert ddpg["train_start_unix"] >= result["variants"]["TD3"]["train_end_unix"]
    assert "one after another" in result["mode"]
    on_disk = json.load(open(out + ".json"))
    reached = min(v["curve_env_steps"][-1] for v in result["variants"].values())
    assert on_disk["common_env_steps"] == reached and len(ddpg["curve_env_steps"]) >= 2
    assert os.path.exists(out + ".md") and os.path.exists(out + ".png")
    assert on_disk["device"] == "cpu:cpu"  # read from the children: the parent starts no backend


def test_merge_puts_runs_of_separate_commands_in_one_table_in_variant_order(tmp_path):
    def part(name, variants, device="gpu:H100", packages=None):
        path = str(tmp_path / name)
        ablation_td3._write(path, {"device": device, "command": f"cmd {name}", "variants": variants,
                                   "packages": packages or {"jax": "9.9.9"}})
        return path + ".json"

    seeds3 = lambda base: _variant([100, 300], [[base, base + 1, base + 2], [base + 10, base + 20, base + 30]])
    a = part("a", {"DDPG (all three off)": _fin(seeds3(5.0)), "TD3": _fin(seeds3(0.0))})
    b = part("b", {"TD3 - policy delay": _fin(seeds3(2.0))})
    out = str(tmp_path / "merged")
    result = ablation_td3.main(ablation_td3.Args(merge=[a, b], out=out))
    assert list(result["variants"]) == ["TD3", "TD3 - policy delay", "DDPG (all three off)"]  # VARIANTS' order
    assert [p["command"] for p in result["merged_from"]] == ["cmd a", "cmd b"] and result["device"] == "gpu:H100"
    js = json.load(open(out + ".json"))
    # the runs' versions, not the merging process's; both kept
    assert js["packages"] == {"jax": "9.9.9"} and js["merge_packages"]["jax"] != "9.9.9"
    assert [p["packages"] for p in js["merged_from"]] == [{"jax": "9.9.9"}] * 2
    assert js["common_env_steps"] == 300
    assert js["variants"]["TD3 - policy delay"]["at_common_steps"]["mean"] == pytest.approx(22.0)  # 12, 22, 32
    assert "| TD3 - policy delay | 22 |" in open(out + ".md").read() and os.path.getsize(out + ".png") > 1000
    with pytest.raises(ValueError, match="variant 'DDPG \\(all three off\\)' is in both"):
        ablation_td3.merge([a, a], out)
    d = part("d", {"TD3 - twin critics": _fin(seeds3(1.0))}, packages={"jax": "0.0.1"})
    assert ablation_td3.merge([a, d], out)["packages"] is None  # runs with different versions: see merged_from
    c = part("c", {"TD3 - twin critics": _fin(_variant([100], [[1.0, 2.0]]))})
    with pytest.raises(ValueError, match="different numbers of seeds"):
        ablation_td3.merge([a, c], out)
    with pytest.raises(FileNotFoundError, match="nothere.json"):
        ablation_td3.merge([a, str(tmp_path / "nothere.json")], out)


def _fin(v):
    v["final_return_per_seed"] = np.asarray(v["curve_eval_return"])[-1].tolist()
    return v


def test_studies_group_variants_one_numeric_leaf_apart_into_sweeps():
    """A fast preset with the preset without weight decay; every variant of another structure, size or
    second numeric field on its own."""
    for name in ("td3_fast", "sac_fast"):
        study = ablation_td3.STUDIES[name]
        groups = ablation_td3.jobs(list(study.short), True, study)
        assert groups[0] == (["fast", "no_weight_decay"], "weight_decay=0.1,0.0"), groups
        assert sorted(v for job, _ in groups for v in job) == sorted(study.short)
        assert all(sweep is None for _, sweep in groups[1:])
        assert ablation_td3.jobs(list(study.short), False, study) == [([v], None) for v in study.short]
    fast = ablation_td3._config(ablation_td3.presets.algo_config("sac", "fast"), ablation_td3.FAST_SAC["- large batch"])
    assert fast == ablation_td3.presets.algo_config("sac", "fast")  # the sizes go to the run, not the Config
    with pytest.raises(ValueError, match="--study 'nope': allowed: td3, td3_fast, sac_fast"):
        ablation_td3.main(ablation_td3.Args(study="nope"))
