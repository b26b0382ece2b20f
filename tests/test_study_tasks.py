"""The study across tasks: reference normalization, the stratified bootstrap, performance profiles and
`compare.py --envs` end to end (training faked with PointMass run folders, as in test_robustness)."""

from __future__ import annotations

import json
import os

import numpy as np
import pytest

from jaxrl_cc.common import stats
from jaxrl_cc.runs import runner
from jaxrl_cc.study import aggregate, tasks
from jaxrl_cc.study.config import StudyConfig
from jaxrl_cc.study.pipeline import plan_study, run_study
from tests.test_robustness import _fake_run


def test_normalized_scores_put_random_at_zero_and_the_reference_at_one():
    ref = tasks.reference("hopper")
    np.testing.assert_allclose(tasks.normalized("hopper", [ref.random, ref.reference, 2 * ref.reference - ref.random]),
                               [0.0, 1.0, 2.0])
    with pytest.raises(ValueError, match="task 'point_mass' has no reference score"):
        tasks.reference("point_mass")
    from jaxrl_cc.envs.base import env_factory

    for env, r in tasks.REFERENCES.items():  # every reference names the Gymnasium task of its env
        assert env_factory(env).gymnasium_id == r.gymnasium_id and r.reference == max(r.zoo.values()) or \
            r.reference_algo not in r.zoo


def test_stratified_bootstrap_resamples_within_tasks():
    # two tasks whose runs agree within each task: every stratified resample pools one run value per draw
    # from each task in the same counts, so the mean never moves; an unstratified bootstrap would
    value, lo, hi = stats.stratified_bootstrap_ci([[0.0, 0.0], [10.0, 10.0]], np.mean)
    assert (value, lo, hi) == (5.0, 5.0, 5.0)
    assert stats.bootstrap_ci([0.0, 0.0, 10.0, 10.0])[1] < 5.0  # the pooled bootstrap does move
    value, lo, hi = stats.stratified_bootstrap_ci([[1.0], [3.0]], np.mean)  # one run per task: no interval
    assert value == 2.0 and np.isnan(lo) and np.isnan(hi)
    x = [np.array([0.1, 0.2, 0.9, 1.0]), np.array([0.5, 0.6, 0.7, 0.8])]
    value, lo, hi = stats.stratified_bootstrap_ci(x, stats.iqm)
    assert value == pytest.approx(np.mean([0.5, 0.6, 0.7, 0.8])) and lo <= value <= hi  # middle 4 of the 8 pooled


def test_aggregates_and_profiles_by_hand():
    per_task = {"a": np.array([0.0, 0.5, 1.5]), "b": np.array([1.0, 0.25, 0.75])}
    assert aggregate.optimality_gap([0.0, 0.5, 1.5, 1.0, 0.25, 0.75]) == pytest.approx((1 + 0.5 + 0 + 0 + 0.75 + 0.25) / 6)
    p = aggregate.performance_profile(per_task, taus=[0.0, 0.5, 1.0, 2.0], num_boot=200)
    np.testing.assert_allclose(p["fraction"], [5 / 6, 3 / 6, 1 / 6, 0.0])  # score > tau
    assert all(lo <= f <= hi for lo, f, hi in zip(p["low"], p["fraction"], p["high"]))
    agg = aggregate.aggregate_metrics(per_task, num_boot=200)
    # pooled and sorted: 0, .25, .5, .75, 1, 1.5; the IQM averages entries floor(6/4)=1 .. ceil(18/4)-1=4
    assert agg["iqm"]["mean"] == pytest.approx(np.mean([0.25, 0.5, 0.75, 1.0])) and agg["median"]["mean"] == 0.625
    assert agg["mean"]["mean"] == pytest.approx(4.0 / 6)


def test_bad_envs_are_refused_naming_the_value():
    with pytest.raises(ValueError, match="--envs point_mass: no reference score"):
        plan_study(StudyConfig(envs=("point_mass",)))
    with pytest.raises(ValueError, match="--envs hoper: unknown env; allowed: .*hopper"):
        plan_study(StudyConfig(envs=("hoper",)))
    with pytest.raises(ValueError, match="--envs names hopper more than once"):
        plan_study(StudyConfig(envs=("hopper", "hopper")))
    with pytest.raises(ValueError, match="--envs .* cannot be combined with --runs"):
        plan_study(StudyConfig(envs=("hopper",), runs=["x"]))


def test_study_across_tasks_writes_each_task_and_the_aggregate(tmp_path, monkeypatch):
    calls = []

    def fake_run(algo=None, run_dir=None, num_seeds=None, preset=None, env=None, **kw):
        calls.append((algo, env, os.path.relpath(run_dir, tmp_path)))
        return _fake_run(run_dir, algo, num_seeds, preset)  # a PointMass run: evaluated cheaply, scored as the task

    monkeypatch.setattr(runner, "run", fake_run)
    root, out = tmp_path / "runs", tmp_path / "report"
    config = StudyConfig(algos=("td3",), quick=True, envs=("hopper", "walker2d"), run_root=str(root), out=str(out),
                         perturbations=("mass",), gym_episodes=0, filmstrips=False)
    paths = run_study(config, argv=["--quick", "--envs", "hopper", "walker2d"])
    assert calls == [("td3", "hopper", "runs/hopper/td3"), ("td3", "walker2d", "runs/walker2d/td3")]
    assert all((out / env / "report.json").exists() for env in ("hopper", "walker2d"))
    agg = json.load(open(paths["json"]))["results"]
    for env in ("hopper", "walker2d"):
        per_seed = json.load(open(out / env / "report.json"))["results"]["algos"]["td3"]["average_return"]["per_seed"]
        np.testing.assert_allclose(agg["algos"]["td3"]["scores"][env], tasks.normalized(env, per_seed))
    pooled = np.concatenate([agg["algos"]["td3"]["scores"][e] for e in ("hopper", "walker2d")])
    assert agg["algos"]["td3"]["aggregates"]["iqm"]["mean"] == pytest.approx(stats.iqm(pooled))
    md = open(paths["md"]).read()
    assert "| hopper | 17 | 3,754 (tqc) |" in md and "## Aggregate normalized score" in md and "| td3 | 2 of 2 |" in md
    assert os.path.getsize(paths["profiles"]) > 10_000



def test_the_random_scores_are_the_committed_measurement():
    path = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "benchmarks",
                        "random_scores_cpu.json")
    measured = json.load(open(path))["tasks"]
    assert set(measured) == set(tasks.REFERENCES)
    for env, r in tasks.REFERENCES.items():
        assert r.random == measured[env]["mean"] and measured[env]["gymnasium_id"] == r.gymnasium_id, env
