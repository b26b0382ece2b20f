"""Every command line turns bad input into one line `error: ...` naming what was wrong, and exit code 2
(`jaxrl_cc.cli.run`, the path each script's `__main__` takes), never a traceback. docs/troubleshooting.md
lists the same inputs and messages: every case's line matches a row of its table, and every row is the
line of a case. Nothing here compiles a training program: a resumed run's checkpoint is checked against
the state's shapes, and a study's found runs against the options, before anything compiles."""

import json
import os
import shutil
import re

import jax
import pytest

from jaxrl_cc import cli
from jaxrl_cc.common import checks
from jaxrl_cc.runs import checkpoint, folder as runs, runner
from jaxrl_cc.algos import td3
from jaxrl_cc.runs.spec import RunSpec
from jaxrl_cc.training.train import make_train
from tests.bad_values import script

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


@pytest.fixture(scope="module")
def folders(tmp_path_factory):
    """Run folders that are wrong in one way each (config.json as a cheap SAC run writes it)."""
    root = tmp_path_factory.mktemp("bad")
    plan = runner.resolve(RunSpec(algo="sac", preset="cheap", num_seeds=1, run_dir=str(root / "no_ckpt")))
    runs.write_config(plan.run_dir, plan.resolved)
    # a TD3 state in the checkpoint of a SAC run (of the same sizes)
    other = str(root / "other_algo")
    os.makedirs(other)
    with open(os.path.join(other, runs.CONFIG), "w") as f:
        json.dump(plan.resolved, f)
    ts = make_train(td3, plan.env).init(jax.random.PRNGKey(0), td3.Config(hidden_sizes=(64, 64)), plan.tc)
    checkpoint.save_train_state(os.path.join(other, runs.CHECKPOINT), jax.tree.map(lambda x: x[None], ts),
                                jax.random.PRNGKey(0), meta={"chunks_done": 1, "train_s": 0.0, "wall_s": 0.0}, step=1)
    corrupt = root / "corrupt"
    corrupt.mkdir()
    (corrupt / runs.CONFIG).write_text('{"algo": "sac", ')
    (root / "a_file").write_text("")
    # finished-looking runs (config, summary, metrics, policy): a TD3 run where a study looks for SAC's,
    # and runs whose summary.json or metrics.csv was cut off while being written
    td3_plan = runner.resolve(RunSpec(algo="td3", preset="cheap", num_seeds=1, run_dir=str(root / "td3_root" / "sac")))
    summary, metrics = '{"train_s": 1.0}', "program,env_steps,eval_return\nseed=0,100,1.5\n"
    for run_dir, resolved, summary_text, metrics_text in (
            (td3_plan.run_dir, td3_plan.resolved, summary, metrics),
            (str(root / "cut_summary"), plan.resolved, '{"train_s": 1.0,\n  "final_', metrics),
            (str(root / "cut_metrics"), plan.resolved, summary, "program,env_steps,eval_return\nseed=0,100")):
        runs.write_config(run_dir, resolved)
        for name, text in ((runs.SUMMARY, summary_text), (runs.METRICS, metrics_text), (runs.POLICY, "")):
            with open(os.path.join(run_dir, name), "w") as f:
                f.write(text)
    # a finished SAC run (its checkpoint's meta says every period is done, summary.json is whole)
    finished = str(root / "finished")
    shutil.copytree(other, finished)
    checkpoint.save_train_state(os.path.join(finished, runs.CHECKPOINT), jax.tree.map(lambda x: x[None], ts),
                                jax.random.PRNGKey(0), meta={"chunks_done": 5, "train_s": 0.0, "wall_s": 0.0}, step=5)
    with open(os.path.join(finished, runs.SUMMARY), "w") as f:
        f.write("{}")
    (root / "mine").mkdir()  # a user's folder: a file that no run writes beside a run's config.json
    shutil.copy(os.path.join(other, runs.CONFIG), root / "mine")
    (root / "mine" / "notes.txt").write_text("mine")
    return root


CASES = [  # (script, argv with {root} for the folders, pattern the one line must contain)
    ("run", ["--resume", "{root}/nope"], r"run folder '.*/nope' does not exist"),
    ("run", ["--resume", "{root}/corrupt"], r"config\.json is not valid JSON"),
    ("run", ["--resume", "{root}/other_algo"], r"checkpoint leaf \['ts'\]\.agent\.actor_params.* has shape \(1, 2\) but the target expects \(1, 4\)"),
    ("run", ["--algo", "ppo", "--preset", "cheap", "--run-dir", "{root}/other_algo"],
     r"--run-dir '.*other_algo' is not empty: it holds a sac run \(preset cheap, run_id \w+\); allowed: a new or empty "
     r"folder, --resume .*other_algo to continue its run, or --overwrite to replace it"),
    ("run", ["--preset", "cheap", "--run-dir", "{root}/mine", "--overwrite"],
     r"--overwrite '.*mine': it holds notes\.txt, which no run writes; allowed: a folder of a run's files only"),
    ("run", ["--resume", "{root}/other_algo", "--overwrite"], r"--overwrite with --resume '.*other_algo' is invalid"),
    ("run", ["--resume", "{root}/other_algo", "--num-seeds", "5", "--set", "actor_lr=0.5", "--total-env-steps", "10"],
     r"--resume .*other_algo: --num-seeds 5 \(the run has 1\); --total-env-steps 10 \(the run has 6000\); --set "
     r"actor_lr=0\.5 \(the run has none\): these would change the run; allowed: a larger --total-env-steps, the stop rules"),
    ("run", ["--resume", "{root}/other_algo", "--num-seeds", "1", "--algo", "sac", "--preset", "default"],
     r"--resume .*other_algo: --preset default \(the run has cheap\): these would change the run"),
    ("run", ["--resume", "{root}/finished"],
     r"--resume .*finished: the run is finished \(5 evaluation periods, 5,256 env steps per program\); allowed: a "
     r"--total-env-steps above 5,256 to extend it"),
    ("run", ["--preset", "cheap", "--sweep", "gamma=1.5,0.9"], r"--sweep gamma=1\.5: Config\.gamma=1\.5 is invalid: must be in \[0, 1\)"),
    ("run", ["--preset", "cheap", "--sweep", "actor_lr=nan,1e-3"], r"--sweep actor_lr=nan: Config\.actor_lr=nan is invalid"),
    ("run", ["--preset", "cheap", "--seed", "2147483647", "--num-seeds", "2"],
     r"seed=2147483647 with num_seeds=2 is invalid; allowed: seeds up to 2147483647"),
    ("run", ["--preset", "cheap", "--total-env-steps", "3000000000"], r"total_env_steps=3000000000 is invalid; allowed: an int in 1\.\.2147483647"),
    ("run", ["--preset", "cheap", "--buffer-size", "2000000000"], r"out of memory \(replay buffer of capacity=2000000000 x 1 copies needs"),
    ("run", ["--preset", "cheap", "--video"], r"--video renders a MuJoCo task; env 'point_mass' has no MuJoCo model"),
    ("run", ["--algo", "sac", "--preset", "cheap", "--devices", "5"], r"devices=5 is invalid; allowed: 'all' or an int in 1\.\.1"),
    ("run", ["--coordinator", "localhost:1234", "--num-processes", "2", "--process-id", "3"],
     r"process_id=3 is invalid; allowed: an int in 0\.\.1 \(--num-processes 2\)"),
    ("run", ["--coordinator", "localhost", "--num-processes", "2", "--process-id", "0"],
     r"coordinator='localhost' is invalid; allowed: HOST:PORT .*port in 1\.\.65535.* or 'auto'"),
    ("run", ["--num-processes", "2"], r"num_processes=2 needs --coordinator; allowed: --coordinator HOST:PORT"),
    ("run", ["--algo", "sac", "--preset", "cheap", "--run-dir", "{root}/a_file/run"], r"--run-dir '.*a_file/run' cannot be written \(Not a directory\)"),
    ("run", ["--algo", "sac", "--preset", "cheap", "--keep-checkpoints", "0"], r"keep_checkpoints=0 is invalid; allowed: an int in 1\.\.2147483647"),
    ("run", ["--algo", "sac", "--num-seeds", "0"], r"num_seeds=0 is invalid; allowed: an int in 1\.\.2147483647"),
    ("run", ["--num-seeds", "abc"], r"--num-seeds: invalid literal for int\(\) with base 10: 'abc' \(see --help\)"),
    ("run", ["--no-such-flag", "1"], r"Unrecognized options: --no-such-flag, 1 \(see --help\)"),
    ("run", ["--num-sedes", "2"], r"Unrecognized options: --num-sedes, 2; perhaps you meant --num-seeds"),
    ("run", ["--algo", "td3", "--preset", "cheap", "--randomize", "wild"], r"--randomize 'wild' is not a preset; allowed: none, mild, strong"),
    ("run", ["--algo", "td3", "--preset", "cheap", "--randomize-range", "mass_scale=2:1"], r"--randomize-range: mass_scale=2:1 has low > high; allowed: LOW <= HIGH"),
    ("run", ["--algo", "td3", "--preset", "cheap", "--randomize-range", "gravity=1:2"], r"--randomize-range: unknown perturbation field 'gravity'; allowed: mass_scale, "),
    ("render", ["{root}/nope"], r"run folder '.*/nope' does not exist"),
    ("render", ["{root}/no_ckpt"], r"no checkpoint/ .* and no policy\.msgpack"),
    ("render", ["{root}/no_ckpt", "--perturbation", "gravity"], r"perturbation 'gravity'.*allowed"),
    ("policy_health", ["{root}/corrupt"], r"config\.json is not valid JSON"),
    ("compare", ["--runs", "{root}/nope"], r"'.*/nope' is not a finished run \(needs summary\.json"),
    ("compare", ["--eval-episodes", "0"], r"eval_episodes=0 is invalid; allowed: an int in 1\.\.2147483647"),
    ("compare", ["--eval-steps", "-1"], r"eval_steps=-1 is invalid; allowed: an int in 1\.\.2147483647"),
    ("compare", ["--num-seeds", "0", "--sweep", "lr"], r"num_seeds=0 is invalid; allowed: an int in 1\.\.2147483647"),
    ("compare", ["--quick", "--budget-s", "nan"], r"budget_s=nan is invalid; allowed: a positive finite number of seconds or None"),
    ("compare", ["--late-fraction", "1.5"], r"late_fraction=1\.5 is invalid; allowed: a number in \[0, 1\]"),
    ("compare", ["--total-env-steps", "sac=0"], r"--total-env-steps sac=0 is invalid; allowed: an int in 1\.\.2147483647"),
    ("compare", ["--eval-every", "td3=1.5"], r"--eval-every td3=1\.5 is invalid; allowed: an int in 1\.\.2147483647"),
    ("compare", ["--filmstrip-push", "-1"], r"filmstrip_push=-1\.0 is invalid; allowed: a finite number >= 0"),
    ("compare", ["--quick", "--algos", "sac", "--run-root", "{root}/td3_root"],
     r"'.*/td3_root/sac' holds a run of algo 'td3', not 'sac' as asked: pass --retrain \(it replaces that run\) or another --run-root"),
    ("compare", ["--runs", "{root}/cut_summary"],
     r"cut_summary/summary\.json is not valid JSON \(.*\): the run was cut off while writing it; rebuild it with: "
     r"python experiments/run\.py --resume .*cut_summary"),
    ("compare", ["--runs", "{root}/cut_metrics"], r"cut_metrics/metrics\.csv line 2: eval_return=None is not a number: the file was cut off"),
    ("compare", ["--num-seeds", "abc"], r"--num-seeds: invalid literal for int\(\) with base 10: 'abc'"),
    ("render", ["{root}/no_ckpt", "--width", "0"], r"width=0 is invalid; allowed: an int in 1\.\.4096"),
    ("render", ["{root}/no_ckpt", "--height", "5000"], r"height=5000 is invalid; allowed: an int in 1\.\.4096"),
    ("render", ["{root}/no_ckpt", "--steps", "0"], r"steps=0 is invalid; allowed: an int in 1\.\.2147483647"),
    ("render", ["{root}/no_ckpt", "--severity", "inf"], r"severity=inf is invalid; allowed: a finite number"),
    ("render", ["{root}/no_ckpt", "--program", "-1"], r"program=-1 is invalid; allowed: an int in 0\.\.2147483647"),
    ("bench", ["random_scores", "--episodes", "0"], r"episodes=0 is invalid; allowed: an int in 1\.\.2147483647"),
    ("bench", ["seeds", "--num-seeds", "0"], r"num_seeds=\[0\] is invalid; allowed: one or more values, each an int in 1\.\."),
    ("bench", ["soak", "--budget-s", "-1"], r"budget_s=-1\.0 is invalid; allowed: a positive finite number of seconds"),
    ("bench", ["seeds", "--num-seeds", "abc"], r"--num-seeds: Could not find valid parse for arguments: \['abc'\]"),
    ("bench", ["random_scores", "--out", "{root}/a_file"], r"--out '.*a_file' is invalid: '.*a_file' exists; allowed: a new path, or --overwrite to replace it"),
    ("bench", ["random_scores", "--commit", "--out", "{root}/r.json"], r"--commit with --out '.*r\.json' is invalid; allowed: one of them \(--commit writes benchmarks/random_scores_cpu\.json\)"),
    ("bench", ["step_jit_ab", "--out", "{root}/a_file/x.json"], r"--out '.*a_file/x\.json' cannot be written \(Not a directory: .*a_file\)"),
    ("bench", ["policy_health", "{root}/no_ckpt", "--commit"], r"--commit is invalid for policy_health; allowed: --out PATH"),
    ("bench", ["env_throughput", "--solver-settings", "8"], r"solver_settings: '8' is invalid; allowed: ITERATIONS,LS_ITERATIONS"),
    ("bench", ["vs_brax", "--algo", "td3", "--brax-budget-s", "60"], r"--brax-budget-s: Brax has no td3 trainer; allowed with --algo sac or ppo"),
    ("bench", ["inloop_eval", "--algos", "sac", "--no-micro"], r"--no-micro with runner_periods=0 is invalid: nothing to measure"),
    ("bench", ["compile_time", "--algos", "nope"], r"unknown algo 'nope'"),
    ("run", ["--algo", "sac", "--preset", "cheap", "--impl", "warp"], r"--impl warp: env 'point_mass' has no MJX physics; allowed: --impl jax"),
    ("run", ["--algo", "sac", "--naconmax", "8"], r"Walker2d\(naconmax=8\) sizes MuJoCo Warp's buffers; it needs impl='warp'"),
    ("bench", ["determinism", "--env", "mars", "--work-dir", "{root}/det"], r"unknown env 'mars'; allowed: walker2d, "),
]


def _entry(name: str):
    if name == "bench":
        from jaxrl_cc.bench import __main__ as bench

        return bench.run
    if name == "policy_health":
        from jaxrl_cc.bench import policy_health

        return lambda argv: policy_health.main(cli.parse(policy_health.Args, argv))
    return script(name).main


def doc_rows() -> list[tuple[str, str, re.Pattern]]:
    """docs/troubleshooting.md's bad-input table: (command, message, the message as a pattern: `...` and
    the placeholders DIR, FILE and PATH stand for any text)."""
    text = open(os.path.join(ROOT, "docs", "troubleshooting.md")).read()
    table = text.split("## Bad input", 1)[1].split("\n\n| command")[1].split("\n\n")[0]
    rows = []
    for line in table.splitlines()[2:]:
        cells = [c.strip() for c in line.strip("|").split("|")]
        command, message = cells[0].strip("`"), cells[-1].strip("`")
        pattern = re.escape(message).replace(re.escape("..."), ".*")
        for placeholder in ("DIR", "FILE", "PATH"):
            pattern = re.sub(rf"\b{placeholder}\b", ".*", pattern)
        rows.append((command, message, re.compile(pattern)))
    return rows


SEEN: dict[int, str] = {}  # case index -> the line it printed (one worker runs the group, in order)


@pytest.mark.xdist_group("bad_input")
@pytest.mark.parametrize("i", range(len(CASES)), ids=[f"{c[0]}:{' '.join(c[1])[:40]}" for c in CASES])
def test_bad_input_exits_2_with_one_line(folders, capsys, i):
    name, argv, pattern = CASES[i]
    argv = [a.format(root=folders) for a in argv]
    assert cli.run(_entry(name), argv) == cli.BAD_INPUT
    err = capsys.readouterr().err
    assert err.startswith("error: ") and err.count("\n") == 1 and "Traceback" not in err, err
    assert re.search(pattern, err), err
    line = err.removeprefix("error: ").strip()
    assert any(r.fullmatch(line) for _, _, r in doc_rows()), f"no row of docs/troubleshooting.md says: {line}"
    SEEN[i] = line


def test_every_kind_of_value_has_a_documented_message():
    """docs/troubleshooting.md shows what each kind of jaxrl_cc.common.checks allows, in a message of its table."""
    messages = [m for _, m, _ in doc_rows()]
    for kind in checks.KINDS.values():
        assert any(f"allowed: {kind.allowed}" in m for m in messages), kind.allowed


ELSEWHERE = ("export.py", "jaxrl_cc.deploy.run")  # rows tests/test_deploy.py checks the same way, with its run folders


@pytest.mark.xdist_group("bad_input")
def test_every_documented_message_is_printed_by_a_case():
    """Each row of the table is the line some case printed (run after the cases, in the same worker)."""
    if len(SEEN) < len(CASES):
        pytest.skip("the cases did not all run in this process")
    for command, message, pattern in doc_rows():
        if command.startswith(ELSEWHERE):
            continue
        assert any(pattern.fullmatch(line) for line in SEEN.values()), f"no case prints {command}: {message}"
