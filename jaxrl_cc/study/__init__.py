"""The comparative study of the seed paper: TD3, SAC, PPO (and DDPG/A2C) on MJX Walker2d-v5 and the other tasks.
Imports every layer up to runs and cli; only bench imports it.

`pipeline.run_study(config.StudyConfig(...))` does what `experiments/compare.py` (its command
line) does; the modules, one job each:

* `config`: `StudyConfig`, every option (imports nothing of jax).
* `pipeline`: `plan_study` (checks and resolves the options), `run_study`, `run_sweeps`.
* `runs`: run folders: read (curves, summary), finished / resumable, `train` (reuse, resume or
  train), `slim`, `collect` (the raw inputs of the report for one run).
* `sweeps`: hyperparameter sensitivity: `resolve_sweep` (`--sweep lr`, `FIELD=V1,...`), `collect_sweep`.
* `evaluation`: the perturbation grid (`evaluate_run`, `precompile_evaluations`) and the Gymnasium
  cross-check (`gym_evaluate_run`), cached in the run folders.
* `filmstrips`: the median seed, rendered nominal and pushed.
* `metrics`: the per-seed metrics, each defined by its docstring; `DEFINITIONS`, as the report quotes them.
* `report`: `analyse` (every number), `write_report` (report.md, report.json, figures).
* `markdown`, `plots`, `paper`: report.md's sections, the figures, the seed paper's table.
* `interface`: the study's only calls into `jaxrl_cc.runs.runner`, `policy_io` and `presets`.

The steps, as `run_study` runs them:

1. Train: each algorithm's N seeds in one vmapped program (`jaxrl_cc.runs.runner.run`) into
   RUN_ROOT/ALGO, checkpointed every few evaluations. The same command run again reuses a
   finished run (summary.json) and resumes an interrupted one from its last checkpoint
   (`runner.run(resume=...)`, the training budget counting the time already spent), so a study
   longer than one device command is finished by repeating the command.
2. Evaluate: every trained seed, nominally and under every perturbation x severity of
   `jaxrl_cc.envs.robustness` (mass, friction, actuator, obs/action noise, pushes, initial noise), in
   ONE compiled call per algorithm (`jaxrl_cc.training.evaluate.run_grid`, vmapped over seeds,
   perturbations and episodes; same initial states in every cell). Cached in RUN_DIR/robustness.npz.
3. Report (OUT/, rewritten after each algorithm so a cut-off run still leaves one):
   report.md (the paper's table with 95% bootstrap CIs over seeds, IQM, probability of
   improvement, sample efficiency at fixed step budgets, stability, wall-clock, robustness by
   severity, our numbers beside the paper's, every definition), report.json (every number, the
   configs, versions, device, command), learning_curves.png (return vs env steps and vs
   training wall-clock, mean and 95% CI band), robustness.png (return vs severity per perturbation).
4. Cross-simulator check (`--gym-episodes G`, Walker2d only): every trained seed's deterministic
   policy also runs in Gymnasium's CPU `Walker2d-v5` (float64 MuJoCo) from the initial states of
   its first G nominal MJX episodes, exported and played as a user deploys it (`jaxrl_cc.deploy`); the report puts the MJX and the
   Gymnasium return side by side. Cached in RUN_DIR/gymnasium.npz.
5. Hyperparameter sensitivity (`--sweep lr`, or `--sweep FIELD=V1,V2,...`): for each algorithm,
   seeds x values of one numeric hyperparameter trained in ONE vmapped program
   (`runner.run(sweep=...)`) into RUN_ROOT/sweep-NAME/ALGO; the report gets the final return
   against the value (sweep.png, log x axis, mean and 95% CI over seeds) and a table.
   See `sweeps.resolve_sweep` for the `lr` alias.

This package imports nothing at import time: import its modules (`from jaxrl_cc.study import
pipeline`); `config` alone loads without jax.
"""
