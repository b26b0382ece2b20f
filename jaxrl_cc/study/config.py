"""The options of the comparative study: `StudyConfig`, `experiments/compare.py`'s command line.

Kept apart from the pipeline (this module imports nothing of jax), so that the command line is
parsed, and `--help` answers, before jax and MuJoCo load. `KINDS` declares the numeric options'
kinds (`jaxrl_cc.common.checks`); `validate()` checks them before anything is trained, and
`jaxrl_cc.study.pipeline.plan_study` the rest (names, combinations, the run folders found).
"""

from __future__ import annotations

from dataclasses import dataclass, field

from jaxrl_cc.common import checks


@dataclass
class StudyConfig:
    """Every option of the study (`experiments/compare.py`'s command line, one flag per field)."""

    algos: tuple[str, ...] = ("td3", "sac", "ppo")
    """algorithms to train and compare (any of sac, td3, ddpg, ppo, a2c), each ALGO or ALGO@PRESET (e.g.
    td3@fast: TD3 under the fast preset, beside td3 under --preset; --quick trains every entry under cheap)"""
    envs: tuple[str, ...] = ()
    """tasks (jaxrl_cc.envs names, e.g. hopper walker2d halfcheetah ant humanoid): the study runs on each
    (RUN_ROOT/ENV/ALGO, report in OUT/ENV/), then OUT/report.md aggregates them (normalized scores, IQM,
    performance profiles; jaxrl_cc.study.aggregate); default: the preset's task alone, in RUN_ROOT/ALGO"""
    num_seeds: int = 5
    """seeds per algorithm, trained together in one vmapped program"""
    seed: int = 0
    """first seed; seeds are seed, seed+1, ..."""
    preset: str = "default"
    """training preset of jaxrl_cc.training.presets: default (Walker2d, GPU), tiny, cheap (PointMass)"""
    quick: bool = False
    """the whole pipeline on a CPU in minutes: preset cheap (PointMass), <= 2 seeds, short evaluation"""
    budget_s: float | None = None
    """training wall-clock budget per algorithm, after compilation (the run stops before an evaluation
    period that would end past it)"""
    total_env_steps: list[str] = field(default_factory=list)
    """per-algorithm env-step caps, ALGO=N ..., e.g. --total-env-steps ppo=20000000 td3=500000"""
    eval_every: list[str] = field(default_factory=list)
    """per-algorithm evaluation periods in env steps, ALGO=N ..., e.g. --eval-every ppo=1000000"""
    stop_at_return: list[str] = field(default_factory=list)
    """per-algorithm target returns, ALGO=R ...: training stops after the first evaluation whose mean over
    seeds reaches R (e.g. --stop-at-return sac=4500 td3=4500 ppo=4000, the goals of their issues)"""
    buffer_size: list[str] = field(default_factory=list)
    """per-algorithm replay capacities (transitions per seed) of off-policy algorithms, ALGO=N ...,
    e.g. --buffer-size sac=5000000 (default: the preset's; a run already in RUN_ROOT with another
    capacity is an error, not silently reused)"""
    physics_precision: str = "highest"
    """precision of the matrix products in Walker2d's physics: highest (true float32, Gymnasium's error on
    every backend) or default (the backend's, TF32 on tensor-core GPUs); runs found in RUN_ROOT must match"""
    eval_in_loop: bool = False
    """train with the evaluation episodes inside the training chunks (`experiments/run.py --eval-in-loop`):
    no pause for evaluating; the curves sit at the env steps of the parameters each result scored"""
    train_only: bool = False
    """train (and --slim) the runs, then stop: no evaluation, no report (a later command without it
    reuses the finished runs and evaluates them)"""
    runs: list[str] = field(default_factory=list)
    """finished run folders to compare instead of training (the algorithm is read from config.json)"""
    run_root: str = "runs/compare"
    """where the runs are trained (RUN_ROOT/ALGO) and found again on a rerun"""
    out: str | None = None
    """report folder (default RUN_ROOT/report)"""
    eval_episodes: int = 10
    """evaluation episodes per seed and perturbation cell"""
    eval_steps: int = 1000
    """maximum steps of an evaluation episode"""
    perturbations: tuple[str, ...] = ("mass", "friction", "actuator", "obs_noise", "action_noise", "push", "init_noise")
    """perturbations of the grid (each at its default severities, jaxrl_cc.envs.robustness.SUITE)"""
    randomize: str | None = None
    """also train each algorithm with this domain randomization preset (jaxrl_cc.envs.randomize: mild, strong) into
    RUN_ROOT/ALGO+PRESET, beside the nominal run; the report then compares their robustness (trade-off table)"""
    uncertainty_sets: tuple[str, ...] = ("rrls_walker_1d", "rrls_walker_2d", "rrls_walker_3d")
    """worst-case evaluation on these uncertainty sets (jaxrl_cc.evaluation.uncertainty.SETS), those defined for the task"""
    uncertainty_points: int = 5
    """grid points per dimension of each uncertainty set (5: 5, 25 and 125 points for the 1-, 2-, 3-d RRLS sets)"""
    step_budgets: tuple[int, ...] = ()
    """env-step budgets for sample efficiency (default: 10, 25, 50, 100% of the shortest run)"""
    early_fraction: float = 0.1
    """early performance: the first this fraction of the training-time evaluations"""
    late_fraction: float = 0.25
    """variance of late performance: the last this fraction of the training-time evaluations"""
    checkpoint_every: int = 5
    """save the whole training state every this many evaluations (what a rerun resumes from)"""
    retrain: bool = False
    """train again from scratch even where RUN_ROOT/ALGO holds a finished or interrupted run"""
    reevaluate: bool = False
    """evaluate again even where RUN_DIR/robustness.npz or gymnasium.npz matches the evaluation settings"""
    gym_episodes: int = 3
    """cross-simulator check: episodes per seed in Gymnasium's CPU Walker2d-v5 (0 disables; at most eval_episodes)"""
    filmstrips: bool = True
    """runs on a Gymnasium task: render each algorithm's median seed, nominal and under a push, into OUT/filmstrips"""
    filmstrip_push: float = 10.0
    """push impulse (N s, one shove per second) of the perturbed filmstrip"""
    slim: bool = False
    """after training, keep only the policy of each run (policy.msgpack) and delete its checkpoint (see `slim`):
    the run folder shrinks to a few MB, to carry the study to another machine; it can no longer be resumed"""
    sweep: str | None = None
    """hyperparameter sensitivity: 'lr' (every learning rate of each algorithm, 5 values around its default;
    3 with --quick), 'lr=V1,V2,...', or 'FIELD=V1,V2,...' / 'FIELD1+FIELD2=V1,...' (algorithms without the field
    are skipped); trained into RUN_ROOT/sweep-NAME/ALGO"""
    sweep_seeds: int | None = None
    """seeds per value of the sweep (default: num_seeds); seeds x values train in one vmapped program"""

    # the numeric fields and their kinds of value (jaxrl_cc.common.checks): each checked before anything is trained
    KINDS = {"num_seeds": "count", "seed": "index", "budget_s": "seconds", "eval_episodes": "count",
             "eval_steps": "count", "uncertainty_points": "count", "step_budgets": "count",
             "early_fraction": "fraction", "late_fraction": "fraction", "checkpoint_every": "count",
             "gym_episodes": "index", "filmstrip_push": "nonnegative", "sweep_seeds": "count"}

    def validate(self) -> StudyConfig:
        """Raise a ValueError naming the option, its value and what is allowed (`KINDS`); checks that need
        neither jax nor the run folders."""
        checks.check_fields(self, self.KINDS)
        for name in ("early_fraction", "late_fraction"):
            if getattr(self, name) == 0:
                raise ValueError(f"{name}=0 is invalid; allowed: a number in (0, 1] (a share of the evaluations)")
        if self.seed + self.num_seeds - 1 > checks.INT_MAX:
            raise ValueError(f"seed={self.seed} with num_seeds={self.num_seeds} is invalid; allowed: seeds up to "
                             f"{checks.INT_MAX} (seed + num_seeds - 1)")
        return self
