"""The GPU stages: each measurement behind a GPU figure in `benchmarks/`, declared as data.

    python -m jaxrl_cc.bench stages                               # name, budget, files, options
    python -m jaxrl_cc.bench.launch train_ppo study_eval           # run them (jaxrl_cc.bench.launch)

A `Stage` is a name, a budget (the longest its process may run), the files it hands back under `$OUT`,
its options (each with its default: `KEY=VALUE` on the launcher's command line, else the environment
variable KEY, else the default) and a builder of its `Step`s from those options. A step is one process
(`python3 ARGS`, its output in `log`) with the file actions (`jaxrl_cc.bench.stage_actions`) run before
and after it. Several stages in one call share its deadline: each step's timeout is the least of its
budget and what is left of the deadline, and a step with less than `min_s` left is skipped.
"""

from __future__ import annotations

import shlex
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field

Action = tuple[str, ...]  # (name in stage_actions.ACTIONS, *its string arguments); "$OUT" is the output folder


@dataclass(frozen=True)
class Step:
    """One process of a stage: `python3 *args`, stdout and stderr in `log`."""

    args: tuple[str, ...]
    """the interpreter's arguments (a script under experiments/, or -m jaxrl_cc.bench NAME ...); empty: no process"""
    log: str = ""
    timed: Callable[[int], tuple[str, ...]] | None = None
    """more arguments computed from the step's timeout in seconds (a training budget within it)"""
    min_s: int = 1
    """skipped when less than this is left of the deadline"""
    env: tuple[tuple[str, str], ...] = ()
    before: tuple[Action, ...] = ()
    after: tuple[Action, ...] = ()
    detach: bool = False
    """started in its own session and left running (it outlives the launcher's command)"""

    def argv(self, limit_s: int) -> tuple[str, ...]:
        """The interpreter's arguments for a timeout of `limit_s` seconds."""
        return self.args + (self.timed(limit_s) if self.timed else ())


@dataclass(frozen=True)
class Stage:
    """A named GPU measurement: `build(options)` gives its steps."""

    name: str
    description: str
    budget_s: int
    returns: tuple[str, ...]
    build: Callable[[Mapping[str, str]], tuple[Step, ...]]
    options: Mapping[str, str] = field(default_factory=dict)


def bench(name: str, *args: str) -> tuple[str, ...]:
    """The interpreter's arguments for `python -m jaxrl_cc.bench NAME ARGS`."""
    return ("-m", "jaxrl_cc.bench", name, *args)


def split(options: Mapping[str, str], key: str) -> tuple[str, ...]:
    """Option `key` as shell words (a list of names, or more arguments)."""
    return tuple(shlex.split(options[key]))


def integer(options: Mapping[str, str], key: str) -> int:
    """Option `key` as an integer (ValueError naming it)."""
    try:
        return int(options[key])
    except ValueError:
        raise ValueError(f"{key}={options[key]!r} is invalid; allowed: an integer") from None


def _vs_brax(name: str, algo: str, ours: int, brax: int, description: str) -> Stage:
    """Ours (5 vmapped seeds) and Brax's trainer on the same task, OURS_S and BRAX_S seconds each."""
    def build(o: Mapping[str, str]) -> tuple[Step, ...]:
        return (Step(bench("vs_brax", "--algo", algo, "--num-seeds", "5", "--budget-s", o["OURS_S"], "--brax-budget-s",
                           o["BRAX_S"], "--run-dir", f"$OUT/{name}_run", "--out", f"$OUT/{name}.json"), f"$OUT/{name}.log"),)
    return Stage(name, description, 590, (f"{name}.json", f"{name}.log", f"{name}_run/"), build,
                 {"OURS_S": str(ours), "BRAX_S": str(brax)})


def _peer(o: Mapping[str, str]) -> tuple[Step, ...]:
    n = o["PEER_SEEDS"]
    return (Step(bench("vs_brax", "--algo", o["PEER_ALGO"], "--num-seeds", n, "--brax-seeds", n, "--repeats",
                       o["PEER_REPEATS"], "--budget-s", o["PEER_S"], "--brax-budget-s", o["PEER_BRAX_S"], "--run-dir",
                       "/tmp/peer_run", *split(o, "PEER_ARGS"), "--out", "$OUT/peer.json"), "$OUT/peer.log"),)


TD3_VARIANTS = "td3 ddpg no_twin no_smoothing no_delay"


def _ablation(o: Mapping[str, str]) -> tuple[Step, ...]:
    steps, study = integer(o, "ABL_STEPS"), o["ABL_STUDY"]
    variants = o["ABL_VARIANTS"] or (TD3_VARIANTS if study == "td3" else "")
    if not variants:
        raise ValueError(f"ABL_VARIANTS is required with ABL_STUDY={study!r}; allowed: variants of that study")
    prefix = "/tmp/td3_ablation_out"
    return (Step(bench("ablation", "--parallel", "--study", study, "--num-seeds", "5", "--total-env-steps",
                  str(steps), "--eval-every", str(steps - 20480), "--budget-s", "400", "--run-root", "/tmp/td3_ablation",
                  *split(o, "ABL_ARGS"), "--variants", *variants.split(), "--out", prefix, "--overwrite"),
                 "$OUT/ablation.log", timed=lambda lim: ("--deadline-s", str(lim - 25)), min_s=integer(o, "ABL_MIN_S"),
                 after=(*(("copy", prefix + s, "$OUT/") for s in (".json", ".md", ".png")),
                        ("join_logs", prefix + ".part-*.log", "$OUT/ablation_parts.log"))),)


def _soak(o: Mapping[str, str]) -> tuple[Step, ...]:
    pad = integer(o, "SOAK_PAD")
    return (Step(bench("soak", "--run-dir", "runs/soak_run", "--out", "$OUT/soak.json"), "$OUT/soak.log",
                 timed=lambda lim: ("--budget-s", str(lim - pad)), min_s=pad + 60,
                 before=(("rm", "runs/soak_run"), ("h100_memory",))),)


def _soak_resume(o: Mapping[str, str]) -> tuple[Step, ...]:
    pad = integer(o, "SOAK_PAD")
    return (Step(bench("soak", "--resume", "--until-wall-s", o["SOAK_UNTIL_S"], "--no-checkpoint", "--run-dir",
                       "runs/soak_run", "--out", "$OUT/soak_part2.json"), "$OUT/soak_part2.log",
                 timed=lambda lim: ("--budget-s", str(lim - pad)), min_s=pad + 60, before=(("h100_memory",),)),)


SOAK_BG = "runs/soak_bg"  # under the ignored runs/, which a warm machine keeps between commands


def _soak_bg(o: Mapping[str, str]) -> tuple[Step, ...]:
    return (Step(bench("soak", "--no-checkpoint", "--budget-s", o["SOAK_BG_S"], "--write-every", "2", "--run-dir",
                       "runs/soak_run", "--out", f"{SOAK_BG}/soak.json", *split(o, "SOAK_ARGS")), f"{SOAK_BG}/soak.log",
                 before=(("rm", "runs/soak_run"), ("rm", SOAK_BG), ("mkdir", SOAK_BG), ("h100_memory",)), detach=True),)


def _soak_watch(o: Mapping[str, str]) -> tuple[Step, ...]:
    return (Step((), before=(("watch", SOAK_BG, "soak.json", "soak.log"),)),)


def _one(bench_name: str, out: str, extra: str, **step: object) -> Callable[[Mapping[str, str]], tuple[Step, ...]]:
    """The builder of a stage of one benchmark writing $OUT/OUT.json and OUT.log, with option `extra`'s arguments."""
    def build(o: Mapping[str, str]) -> tuple[Step, ...]:
        return (Step(bench(bench_name, *split(o, extra), "--out", f"$OUT/{out}.json"), f"$OUT/{out}.log", **step),)
    return build


def _multi_gpu(o: Mapping[str, str]) -> tuple[Step, ...]:
    return (Step(bench("multi_gpu", "--num-seeds", "16", *split(o, "MG_ARGS"), "--out", "$OUT/multi_gpu.json"),
                 "$OUT/multi_gpu.log", min_s=integer(o, "MG_MIN_S"), env=(("NCCL_NVLS_ENABLE", "0"),)),)


def _to_goal(o: Mapping[str, str]) -> tuple[Step, ...]:
    warm = ("--warm-stop-at-wall-s", o["TG_WARM_S"]) if o["TG_WARM_S"] else ()
    return (Step(bench("to_goal", "--algos", *split(o, "TG_ALGOS"), "--parts", *split(o, "TG_PARTS"), "--stop-at-wall-s",
                       o["TG_S"], *warm, *split(o, "TG_ARGS"), "--out", "$OUT/to_goal.json"), "$OUT/to_goal.log"),)


def _warp(o: Mapping[str, str]) -> tuple[Step, ...]:
    return (Step(bench("warp_throughput", *split(o, "WT_ARGS"), "--out", "$OUT/warp_throughput.json"),
                 "$OUT/warp_throughput.log", before=(("install_warp",),)),)


def _compile_time(o: Mapping[str, str]) -> tuple[Step, ...]:
    return (Step(bench("compile_time", "--algos", *split(o, "CT_ALGOS"), "--parts", *split(o, "CT_PARTS"), "--out",
                       "$OUT/compile_time.json"), "$OUT/compile_time.log"),)


def _eval_wallclock(o: Mapping[str, str]) -> tuple[Step, ...]:
    return tuple(Step(bench("inloop_eval", "--algos", a, "--no-micro", "--runner-periods", o["EW_PERIODS"], "--out",
                            f"$OUT/eval_wallclock_{a}.json"), f"$OUT/eval_wallclock_{a}.log") for a in split(o, "EW_ALGOS"))


def _inloop_eval(o: Mapping[str, str]) -> tuple[Step, ...]:
    return tuple(Step(bench("inloop_eval", "--algos", a, "--iters", "10" if a in ("ppo", "a2c") else "100", "--out",
                            f"$OUT/inloop_eval_{a}.json"), f"$OUT/inloop_eval_{a}.log") for a in split(o, "IE_ALGOS"))


def _fast(o: Mapping[str, str]) -> tuple[Step, ...]:
    return tuple(Step(("experiments/run.py", "--algo", a, "--preset", "fast", "--num-seeds", "5", "--eval-in-loop",
                       "--stop-at-return", o["FAST_GOAL"], "--stop-at-wall-s", o["FAST_S"], "--no-checkpoint", "--run-dir",
                       f"/tmp/fast_{a}", *split(o, "FAST_ARGS")), f"$OUT/fast_{a}.log", before=(("rm", f"/tmp/fast_{a}"),),
                      after=tuple(("copy", f"/tmp/fast_{a}/{f}", f"$OUT/fast_{a}_{f}") for f in ("summary.json", "metrics.csv")))
                 for a in split(o, "FAST_ALGOS"))


def _train(algo: str) -> Callable[[Mapping[str, str]], tuple[Step, ...]]:
    """The builder of train_ALGO: the study's run of `algo`, stopped at its goal or after OURS_S seconds of training."""
    def build(o: Mapping[str, str]) -> tuple[Step, ...]:
        pad, most = integer(o, "TRAIN_PAD"), integer(o, "OURS_S")
        return (Step(("experiments/compare.py", "--algos", algo, "--train-only", "--slim", "--stop-at-return",
                      f"{algo}={o['GOAL']}", "--checkpoint-every", "1000", "--run-root", "runs/compare", *split(o, "TRAIN_ARGS")),
                     f"$OUT/train_{algo}.log", timed=lambda lim: ("--budget-s", str(min(most, lim - pad))), min_s=pad + 60,
                     before=(("unpack_study",),),
                     after=(("copy", f"runs/compare/{algo}/summary.json", f"$OUT/train_{algo}_summary.json"), ("pack_study",))),)
    return build


def _study_eval(o: Mapping[str, str]) -> tuple[Step, ...]:
    return (Step(("experiments/compare.py", "--algos", *split(o, "STUDY_ALGOS"), "--slim", "--run-root", "runs/compare",
                  *split(o, "STUDY_ARGS")), "$OUT/study_eval.log", min_s=60, env=(("MUJOCO_GL", "egl"),),
                 before=(("unpack_study",), ("gl",)), after=(("pack_study",),)),)


def _study(name: str, algos: str) -> Callable[[Mapping[str, str]], tuple[Step, ...]]:
    """The builder of study_ALGO: train `algos` (300 s each, the finished ones reused), evaluate and report."""
    def build(o: Mapping[str, str]) -> tuple[Step, ...]:
        return (Step(("experiments/compare.py", "--algos", *algos.split(), "--slim", "--budget-s", "300", "--run-root",
                      "runs/compare"), f"$OUT/{name}.log", env=(("MUJOCO_GL", "egl"),), before=(("unpack_study",), ("gl",)),
                     after=(("pack_study",),)),)
    return build


def _train_stage(algo: str, goal: int) -> Stage:
    return Stage(f"train_{algo}", f"{algo}'s 5 seeds as the study trains them, to return {goal} or OURS_S s of training: "
                 "the 8-minute result and the study's run (carry $OUT/study.tgz on as .study.tgz)", 560,
                 (f"train_{algo}.log", f"train_{algo}_summary.json", "study.tgz"), _train(algo),
                 {"OURS_S": "410", "TRAIN_PAD": "120", "GOAL": str(goal), "TRAIN_ARGS": ""})


def _study_stage(algo: str, algos: str) -> Stage:
    return Stage(f"study_{algo}", f"the study with {algo} added ({algos}): 300 s of training, perturbation grid, "
                 "Gymnasium check, report; carry .study.tgz and .gl", 570, (f"study_{algo}.log", "study.tgz"),
                 _study(f"study_{algo}", algos))


STAGES: dict[str, Stage] = {s.name: s for s in (
    _vs_brax("sac_vs_brax", "sac", 220, 220, "ours and Brax's SAC, 220 s each in one command (the SAC figure)"),
    _vs_brax("sac_8min", "sac", 410, 0, "SAC alone, 410 s after compiling: the 8-minute goal, the return at 1M steps"),
    _vs_brax("td3_8min", "td3", 410, 0, "TD3, 5 seeds, 410 s after compiling (the TD3 figure)"),
    _vs_brax("ppo_vs_brax", "ppo", 200, 200, "ours and Brax's PPO, 200 s each (the PPO figure)"),
    _vs_brax("ppo_8min", "ppo", 400, 0, "PPO alone, 400 s after compiling (the PPO 8-minute figure)"),
    Stage("peer", "ours against Brax at equal work, PEER_SEEDS each (Brax's one after the other), PEER_REPEATS times",
          590, ("peer.json", "peer.log"), _peer, {"PEER_ALGO": "ppo", "PEER_SEEDS": "1", "PEER_REPEATS": "1",
                                                  "PEER_S": "120", "PEER_BRAX_S": "120", "PEER_ARGS": ""}),
    Stage("ablation", "TD3, TD3 minus each fix, DDPG at equal env steps: a process per variant (the ablation table)",
          590, ("ablation.log", "td3_ablation_out.json", "td3_ablation_out.md", "td3_ablation_out.png", "ablation_parts.log"),
          _ablation, {"ABL_STUDY": "td3", "ABL_VARIANTS": "", "ABL_STEPS": "771072", "ABL_MIN_S": "300", "ABL_ARGS": ""}),
    Stage("soak", "SAC at 8 seeds x 1024 envs, batch 4096, 20M buffer a seed, trained for the budget less SOAK_PAD "
          "(compile, final checkpoint): memory and throughput over time (reliability)", 590, ("soak.json", "soak.log"),
          _soak, {"SOAK_PAD": "170"}),
    Stage("soak_resume", "the soak resumed from runs/soak_run on the same warm machine, until both parts reach "
          "SOAK_UNTIL_S of training (reliability)", 590, ("soak_part2.json", "soak_part2.log"), _soak_resume,
          {"SOAK_PAD": "200", "SOAK_UNTIL_S": "600"}),
    Stage("soak_bg", "the soak as a detached process, SOAK_BG_S of training, outliving its command: follow it with "
          "soak_watch (reliability)", 590, (), _soak_bg, {"SOAK_BG_S": "600", "SOAK_ARGS": ""}),
    Stage("soak_watch", "hands back the detached soak's JSON and log every 5 s until it ends or the deadline", 590,
          ("soak.json", "soak.log"), _soak_watch),
    Stage("determinism", "4 short SAC runs in fresh processes, with and without deterministic ops: same bits, its cost",
          590, ("determinism.json", "determinism.log"), _one("determinism", "determinism", "DET_ARGS"), {"DET_ARGS": ""}),
    Stage("multi_gpu", "16 SAC seeds sharded over 1, 2, 4, 8 GPUs (as many as the host has): scaling (docs/multi_gpu.md)",
          590, ("multi_gpu.json", "multi_gpu.log"), _multi_gpu, {"MG_ARGS": "", "MG_MIN_S": "150"}),
    Stage("step_jit_ab", "Walker2d.step's per-instance jit against the inline step, 4096 envs: same speed?", 290,
          ("step_jit_ab.json", "step_jit_ab.log"), _one("step_jit_ab", "step_jit_ab", "AB_ARGS"), {"AB_ARGS": ""}),
    Stage("physics_precision", "Walker2d at physics_precision highest and default: error against Gymnasium, env steps/s",
          560, ("physics_precision.json", "physics_precision.log"),
          _one("physics_precision", "physics_precision", "PP_ARGS"), {"PP_ARGS": ""}),
    Stage("to_goal", "run.py in fresh processes, 5 seeds evaluating in the loop: seconds from launch to the goal, cold "
          "and with a warm compilation cache", 590, ("to_goal.json", "to_goal.log"), _to_goal,
          {"TG_ALGOS": "sac", "TG_PARTS": "cold warm", "TG_S": "400", "TG_WARM_S": "", "TG_ARGS": ""}),
    Stage("warp", "MJX's Warp implementation against its JAX one, physics steps/s per batch (warp-lang joined from the "
          "parts carried in .warp1/ .warp2/ .warp3/)", 590, ("warp_throughput.json", "warp_throughput.log"), _warp,
          {"WT_ARGS": ""}),
    Stage("compile_time", "each program's trace and compile seconds, the runner's start-up cold and warm, per algorithm",
          590, ("compile_time.json", "compile_time.log"), _compile_time,
          {"CT_ALGOS": "sac td3 ppo", "CT_PARTS": "cold warm programs"}),
    Stage("eval_wallclock", "the runner over EW_PERIODS evaluation periods, evaluating after each chunk and in the loop: "
          "what evaluation adds to wall-clock", 590, ("eval_wallclock_ALGO.json", "eval_wallclock_ALGO.log"),
          _eval_wallclock, {"EW_ALGOS": "sac", "EW_PERIODS": "2"}),
    Stage("inloop_eval", "a training chunk with and without the in-loop evaluation, and the separate evaluation",
          590, ("inloop_eval_ALGO.json", "inloop_eval_ALGO.log"), _inloop_eval, {"IE_ALGOS": "sac ppo"}),
    Stage("fast", "the fast preset, 5 seeds evaluating in the loop, to FAST_GOAL or FAST_S s of training (the fast "
          "preset's figure)", 300, ("fast_ALGO.log", "fast_ALGO_summary.json", "fast_ALGO_metrics.csv"), _fast,
          {"FAST_ALGOS": "td3 sac", "FAST_GOAL": "4500", "FAST_S": "270", "FAST_ARGS": ""}),
    _train_stage("sac", 4500), _train_stage("td3", 4500), _train_stage("ppo", 4000),
    Stage("study_eval", "the study of the finished runs in .study.tgz, nothing trained: perturbation grid, Gymnasium "
          "check, report (docs/study.md)", 560, ("study_eval.log", "study.tgz"), _study_eval,
          {"STUDY_ALGOS": "td3 sac ppo", "STUDY_ARGS": "--no-filmstrips"}),
    _study_stage("td3", "td3"), _study_stage("sac", "td3 sac"), _study_stage("ppo", "td3 sac ppo"),
)}


def resolve(stage: Stage, given: Mapping[str, str], environ: Mapping[str, str]) -> dict[str, str]:
    """`stage`'s options: each from `given` (KEY=VALUE of the command line), else `environ`, else its default."""
    return {k: given.get(k, environ.get(k, default)) for k, default in stage.options.items()}


def plan(names: list[str], given: Mapping[str, str], environ: Mapping[str, str]) -> list[tuple[Stage, tuple[Step, ...]]]:
    """Each named stage with its steps, every name and option checked first (ValueError, one line)."""
    unknown = [n for n in names if n not in STAGES]
    if unknown or not names:
        raise ValueError((f"stage {unknown[0]!r} is unknown" if unknown else "no stage named")
                         + f"; allowed: {' '.join(STAGES)}")
    stray = sorted(set(given) - {k for n in names for k in STAGES[n].options})
    if stray:
        raise ValueError(f"option {stray[0]} is invalid for {' '.join(names)}; allowed: "
                         f"{' '.join(sorted({k for n in names for k in STAGES[n].options})) or 'none'}")
    return [(STAGES[n], STAGES[n].build(resolve(STAGES[n], given, environ))) for n in names]


def listing() -> str:
    """The stages as a table: name, budget, files returned under $OUT, options with defaults, description."""
    rows = [f"{'stage':<18} {'budget':>7}  files under $OUT; options\n"]
    for s in STAGES.values():
        options = " ".join(f"{k}={shlex.quote(v)}" for k, v in s.options.items())
        rows.append(f"{s.name:<18} {s.budget_s:>6}s  {' '.join(s.returns) or '-'}\n{'':<28}{s.description}\n"
                    + (f"{'':<28}options: {options}\n" if options else ""))
    return "".join(rows) + ("\nrun: python -m jaxrl_cc.bench.launch STAGE [STAGE ...] [KEY=VALUE ...]  "
                            "(OUT names the folder; stages share --deadline-s)")
