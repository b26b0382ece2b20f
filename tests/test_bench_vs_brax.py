"""The vs-Brax comparison arithmetic (time to a common return, its bracket) and plot, on made-up curves."""


import numpy as np
import pytest

from jaxrl_cc.bench import vs_brax as bench_vs_brax


def _result():
    ours = {"algo": "ppo", "compile_and_warmup_s": 60.0, "curve_wall_s_total": [100.0, 150.0, 200.0],
            "curve_eval_return": [[100.0, 300.0], [500.0, 700.0], [1000.0, 1400.0]]}  # means 200, 600, 1200
    brax = [{"env_steps": [0, 10, 20], "eval_return": [10.0, 400.0, 800.0], "wall_s_total": [50.0, 120.0, 190.0]}]
    return ours, brax


def test_compare_hand_computed():
    ours, brax = _result()
    mean = np.mean(np.asarray(ours["curve_eval_return"]), axis=1)
    c = bench_vs_brax.compare(ours, mean, brax)
    # common = 0.9 * min(1200, 800) = 720: ours first >= 720 at 200 s (600 at 150 s), Brax at 190 s (400 at 120 s)
    assert c["common_return"] == pytest.approx(720.0)
    assert c["ours_wall_s_to_common"] == 200.0 and c["brax_wall_s_to_common"] == 190.0
    assert c["brax_over_ours_time_ratio"] == pytest.approx(0.95)
    assert c["ours_crossing_bracket_s"] == (150.0, 200.0) and c["brax_crossing_bracket_s"] == (120.0, 190.0)
    assert c["time_ratio_bounds_from_eval_points"] == pytest.approx((120 / 200, 190 / 150))
    # equal wall-clock = the shorter run, 190 s: ours interpolated between 150 s (600) and 200 s (1200)
    assert c["equal_wall_s"] == 190.0
    assert c["ours_mean_return_at_equal_wall"] == pytest.approx(600 + 0.8 * 600)
    assert c["brax_mean_return_at_equal_wall"] == pytest.approx(800.0)


def test_brax_seeds_run_one_after_the_other():
    # two Brax seeds: the mean curve (205, 420, 810) at the summed times (100, 240, 380); ours as above
    ours, brax = _result()
    brax.append({"env_steps": [0, 10, 20], "eval_return": [400.0, 440.0, 820.0], "wall_s_total": [50.0, 120.0, 190.0]})
    c = bench_vs_brax.compare(ours, np.mean(np.asarray(ours["curve_eval_return"]), axis=1), brax)
    assert c["common_return"] == pytest.approx(0.9 * 810) and c["brax_seeds"] == 2
    assert c["brax_wall_s_to_common"] == 380.0 and c["brax_crossing_bracket_s"] == (240.0, 380.0)
    assert c["brax_over_ours_time_ratio"] == pytest.approx(380.0 / 200.0)


def test_repeats_give_the_hull_of_their_bounds_and_say_whether_it_holds_one():
    reps = [{"brax_over_ours_time_ratio": 2.0, "time_ratio_bounds_from_eval_points": (1.5, 2.5)},
            {"brax_over_ours_time_ratio": 2.4, "time_ratio_bounds_from_eval_points": (1.8, 3.0)},
            {"brax_over_ours_time_ratio": 1.6, "time_ratio_bounds_from_eval_points": (1.2, 2.1)}]
    peer = bench_vs_brax.summarize_repeats(reps)
    assert peer["interval"] == (1.2, 3.0) and peer["contains_one"] is False and peer["median_ratio"] == 2.0
    reps[2]["time_ratio_bounds_from_eval_points"] = (0.9, 2.1)
    assert bench_vs_brax.summarize_repeats(reps)["contains_one"] is True
    reps[1] = {}  # a repeat in which one side never reached the common return
    assert bench_vs_brax.summarize_repeats(reps)["interval"] is None
    with pytest.raises(ValueError, match=r"repeats=0 is invalid; allowed: an int in 1\.\."):
        bench_vs_brax.Args(repeats=0).validate()


def test_bracket_starts_when_training_starts():
    # reached at the first evaluation: the crossing lies between the start and that evaluation
    assert bench_vs_brax.time_bracket([100.0, 150.0], [900.0, 950.0], 500.0, 60.0) == (60.0, 100.0)
    assert bench_vs_brax.time_bracket([100.0, 150.0], [1.0, 2.0], 500.0, 60.0) is None


def test_plot_writes_png(tmp_path):
    ours, brax = _result()
    mean = np.mean(np.asarray(ours["curve_eval_return"]), axis=1)
    result = {"device": "cpu:cpu", "ours": ours, "brax": brax,
              "comparison": bench_vs_brax.compare(ours, mean, brax)}
    path = tmp_path / "vs.png"
    bench_vs_brax.plot_vs_brax(result, str(path))
    assert path.stat().st_size > 5000
