"""The seed paper's table (Walker2d-v2, Gym, one seed each; its definitions are not given), as the report quotes it."""

from __future__ import annotations

PAPER = {
    "td3": {"average_return": 3813.95, "std_return": 576.61, "variance_return": 332480.03,
            "return_under_perturbation": 3647.41, "std_under_perturbation": 733.57, "early_performance": 124.91,
            "late_variance": 1349864.11, "total_training_time_s": 1068.33, "time_per_episode_s": 1.06},
    "sac": {"average_return": 3116.83, "std_return": 664.44, "variance_return": 441478.84,
            "return_under_perturbation": 3134.54, "std_under_perturbation": 698.14, "early_performance": 58.94,
            "late_variance": 255100.31, "total_training_time_s": 2688.49, "time_per_episode_s": 2.06},
    "ppo": {"average_return": 1202.52, "std_return": 674.11, "variance_return": 454425.07,
            "return_under_perturbation": 329.49, "std_under_perturbation": 597.66, "early_performance": 360.79,
            "late_variance": 666714.38, "total_training_time_s": 1809.78, "time_per_episode_s": 1.81},
}
"""{algo: {metric: the paper's value}}, for the metrics of `PAPER_ROWS`."""

PAPER_ROWS = (("average_return", "Average Return"), ("std_return", "Standard Deviation of Return"),
              ("variance_return", "Variance of Return"), ("return_under_perturbation", "Average Return under Perturbation"),
              ("std_under_perturbation", "Standard Deviation under Perturbation"),
              ("early_performance", "Early Performance"), ("late_variance", "Variance of Late Performance"),
              ("total_training_time_s", "Total Training Time (seconds)"),
              ("time_per_episode_s", "Average Time per Episode (seconds)"))
"""The paper's rows, in its order: (metric key of the analysis, the paper's label)."""
