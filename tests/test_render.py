"""Loading a run's policy back from its folder, and rendering it (video + filmstrip) headless.

The run folder is built cheaply: an untrained vmapped TrainState of 2 programs, saved in the
runner's format (config.json + orbax checkpoint); no MJX step is compiled for it. Rendering
needs an OpenGL context (MUJOCO_GL=egl through Mesa on a CPU); the render tests are skipped,
with the packages to install, only when none can be made. The whole file takes ~35 s on a 2-core CPU,
most of it compiling one MJX rollout.
"""

import dataclasses
import json
import os
import shutil

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxrl_cc.evaluation import render
from jaxrl_cc.runs import checkpoint, policy_io, runner
from jaxrl_cc.training import presets
from jaxrl_cc.algos import sac
from jaxrl_cc.envs import make_env
from jaxrl_cc.envs.walker2d import Walker2d
from jaxrl_cc.training.train import make_train, state_axes

NUM_STEPS = 12


def _plain(config):
    return {f.name: getattr(config, f.name) for f in dataclasses.fields(config)}


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    """(run folder, in-memory TrainState) in the format of `runner.run` with algo=sac, preset=tiny, 2 seeds."""
    path = str(tmp_path_factory.mktemp("run"))
    env, config, tc = Walker2d(), presets.algo_config("sac", "tiny"), presets.train_config("sac", "tiny")
    tr = make_train(sac, env)
    axes = state_axes(jax.eval_shape(lambda k: tr.init(k, config, tc), jax.random.PRNGKey(0)))
    keys = jnp.stack([jax.random.PRNGKey(0), jax.random.PRNGKey(1)])
    ts = jax.jit(jax.vmap(lambda k: tr.init(k, config, tc), out_axes=axes))(keys)
    resolved = {"algo": "sac", "preset": "tiny", "env": "walker2d", "env_options": {"physics_precision": "highest"},
                "labels": ["seed=0", "seed=1"],
                "sweep_field": None, "sweep_values": [None], "algo_config": _plain(config),
                "train_config": _plain(tc), "device": "cpu", "packages": checkpoint.package_versions()}
    with open(os.path.join(path, "config.json"), "w") as f:
        json.dump(resolved, f, indent=2, default=str)
    checkpoint.save_train_state(os.path.join(path, "checkpoint"), ts, jax.random.PRNGKey(0), meta={"config": resolved})
    return path, ts


@pytest.fixture(scope="module")
def gl():
    try:
        render.check_rendering()
    except render.RenderUnavailable as err:
        pytest.skip(f"no OpenGL context on this machine: {err}")


def test_load_run_restores_the_whole_state(run_dir):
    path, ts = run_dir
    algo, config, tc, env, restored = policy_io.load_run(path)
    assert algo is sac and config == presets.algo_config("sac", "tiny") and tc == presets.train_config("sac", "tiny")
    assert isinstance(env, Walker2d)
    assert restored.agent.step.shape == ()  # the shared update counter stays unbatched, as in the runner
    assert jax.tree.structure(restored) == jax.tree.structure(ts)
    for x, y in zip(jax.tree.leaves(ts), jax.tree.leaves(restored)):
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y))


@pytest.mark.parametrize("program", [0, 1])
def test_restored_policy_acts_exactly_as_in_memory(run_dir, program):
    path, ts = run_dir
    policy, params = policy_io.load_policy(path, program=program)
    config = presets.algo_config("sac", "tiny")
    mem_params = jax.tree.map(lambda x: x[program], ts.agent.actor_params)
    obs = jax.random.normal(jax.random.PRNGKey(3), (5, 17))
    expected = sac.act(mem_params, obs, jax.random.PRNGKey(0), config, True)
    np.testing.assert_array_equal(np.asarray(policy(obs)), np.asarray(expected))
    single = sac.act(mem_params, obs[0], jax.random.PRNGKey(0), config, True)  # unbatched obs too
    np.testing.assert_array_equal(np.asarray(policy(obs[0])), np.asarray(single))
    other = jax.tree.map(lambda x: x[1 - program], ts.agent.actor_params)
    assert not np.allclose(np.asarray(expected), np.asarray(sac.act(other, obs, None, config, True)))


def test_bad_run_folder_program_and_perturbation_are_clear_errors(run_dir, tmp_path):
    path, _ = run_dir
    with pytest.raises(FileNotFoundError, match="does not exist"):
        policy_io.load_run(str(tmp_path / "missing"))
    with pytest.raises(FileNotFoundError, match="no config.json"):
        policy_io.load_run(str(tmp_path))
    with pytest.raises(ValueError, match=r"program=2 is out of range: this run has 2 program\(s\)"):
        policy_io.load_policy(path, program=2)
    with pytest.raises(ValueError, match="unknown perturbation 'wind'; allowed: none, mass, friction"):
        policy_io.render_run(path, perturbation="wind")
    with pytest.raises(ValueError, match="friction_scale must be > 0"):
        render.make_perturbation("friction", 1.5)
    assert render.make_perturbation("none", 3.0) is None and render.make_perturbation(None) is None
    assert float(render.make_perturbation("mass", 0.5).mass_scale) == 1.5


def test_render_run_writes_readable_video_and_filmstrip(run_dir, gl, tmp_path):
    from PIL import Image

    path, _ = run_dir
    out = str(tmp_path / "videos")
    res = policy_io.render_run(path, program=1, num_steps=NUM_STEPS, width=64, height=48, frame_every=1,
                            filmstrip_frames=4, out_dir=out, progress=False)
    # frames of the requested size, not blank, changing over time
    assert res.frames.shape == (res.episode_length + 1, 48, 64, 3) and res.frames.dtype == np.uint8
    assert 1 <= res.episode_length <= NUM_STEPS
    assert all(f.std() > 5 for f in res.frames)
    assert np.abs(res.frames[0].astype(int) - res.frames[-1].astype(int)).sum() > 0
    # files: the names carry the return and length; the video and PNG read back
    for f in (res.video, res.filmstrip):
        assert os.path.dirname(f) == out and f"length{res.episode_length}" in f and "sac_seed1_nominal_return" in f
    assert res.video.endswith(".mp4" if render.video_writer() == "mp4" else ".gif")
    if res.video.endswith(".gif"):
        with Image.open(res.video) as im:
            assert im.size == (64, 48) and im.n_frames == len(res.frames)
    else:
        import imageio.v2 as imageio

        video = imageio.mimread(res.video)
        assert len(video) == len(res.frames) and video[0].shape == (48, 64, 3)
    with Image.open(res.filmstrip) as im:
        strip = np.asarray(im.convert("RGB"))
    assert strip.shape[1] > strip.shape[0] and strip.std() > 5
    # a slimmed run (config.json + policy.msgpack, no checkpoint), as committed under benchmarks/
    slim = tmp_path / "slim"
    slim.mkdir()
    shutil.copy(os.path.join(path, "config.json"), slim / "config.json")
    shutil.move(policy_io.export_policy(path), slim / policy_io.POLICY_FILE)
    again = policy_io.render_run(str(slim), program=1, num_steps=NUM_STEPS, width=64, height=48, frame_every=1,
                              filmstrip_frames=4, out_dir=str(tmp_path / "slim_videos"), progress=False)
    np.testing.assert_array_equal(again.frames, res.frames)
    os.remove(slim / policy_io.POLICY_FILE)
    with pytest.raises(FileNotFoundError, match="no checkpoint/ .* and no policy.msgpack"):
        policy_io.render_run(str(slim), program=1, num_steps=NUM_STEPS, progress=False)


def test_perturbed_rollout_differs_and_severity_zero_is_nominal(run_dir):
    path, ts = run_dir
    policy, _ = policy_io.load_policy(path, program=0)
    env = make_env("walker2d")  # the instance render_run used: its compiled rollout is reused
    nominal = render.run_episode(env, policy, NUM_STEPS, seed=0)
    zero = render.run_episode(env, policy, NUM_STEPS, seed=0, perturbation=render.make_perturbation("mass", 0.0))
    heavy = render.run_episode(env, policy, NUM_STEPS, seed=0, perturbation=render.make_perturbation("mass", 1.0))
    np.testing.assert_allclose(zero.qpos, nominal.qpos, atol=1e-6)
    assert not np.allclose(heavy.qpos[-1], nominal.qpos[-1])
    np.testing.assert_allclose(nominal.episode_return, nominal.rewards.sum(), rtol=1e-6)


def test_no_opengl_context_is_a_clear_error(monkeypatch):
    import mujoco

    model = mujoco.MjModel.from_xml_path(Walker2d().xml_file)
    monkeypatch.setenv("MUJOCO_GL", "bogus")
    with pytest.raises(render.RenderUnavailable, match="MUJOCO_GL='bogus' cannot render offscreen here"):
        render.FrameRenderer(model, 8, 8)


def test_missing_backend_library_names_the_variable_and_package():
    """In a fresh process (a failed OpenGL import would poison this one): OSMesa, installed or not."""
    import subprocess
    import sys

    code = ("import os, jaxrl_cc.evaluation.render as r, mujoco\n"
            "from jaxrl_cc.envs.walker2d import gymnasium_xml_path\n"
            "os.environ['MUJOCO_GL'] = 'osmesa'\n"
            "try:\n    r.FrameRenderer(mujoco.MjModel.from_xml_path(gymnasium_xml_path()), 8, 8).close(); print('OK')\n"
            "except r.RenderUnavailable as e:\n    print('ERR', e)\n")
    env = {k: v for k, v in os.environ.items() if k not in ("MUJOCO_GL", "PYOPENGL_PLATFORM")}
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=120).stdout
    assert out.startswith("OK") or ("MUJOCO_GL=osmesa" in out and "apt-get install libosmesa6" in out), out


@pytest.mark.slow
def test_render_a_real_tiny_run(tmp_path, gl):
    """The real runner's folder (trains the tiny preset, ~1-2 min on CPU), rendered under a perturbation."""
    path = str(tmp_path / "run")
    runner.run(algo="td3", preset="tiny", num_seeds=2, run_dir=path, quiet=True)
    policy, _ = policy_io.load_policy(path, program=1)
    algo, config, _, _, ts = policy_io.load_run(path)
    assert int(ts.env_steps[1]) > 0 and ts.agent.step.shape == ()
    res = policy_io.render_run(path, program=1, perturbation="friction", severity=0.3, num_steps=20, width=32,
                            height=32, frame_every=2, progress=False)
    assert "td3_seed1_friction0.3_return" in res.video and os.path.isfile(res.filmstrip)


def test_study_filmstrips_render_the_median_seed_nominal_and_pushed(run_dir, gl, tmp_path):
    """The comparative study's report embeds the median seed's filmstrips, nominal and under pushes."""
    from jaxrl_cc.study import filmstrips, markdown

    # returns [S, P, E]: cell 0 is nominal; the median of 3 seeds (5, 1, 3) is seed 2, of 2 seeds the lower one
    assert filmstrips.median_program(np.array([[[5.0, 5.0], [0, 0]], [[1.0, 1.0], [9, 9]], [[3.0, 3.0], [0, 0]]])) == 2
    two = np.array([[[5.0, 5.0]], [[1.0, 1.0]]])
    assert filmstrips.median_program(two) == 1
    path, _ = run_dir
    out = str(tmp_path / "report")
    f = filmstrips.render_filmstrips(path, out, two, push=10.0, num_steps=NUM_STEPS, width=32, height=24)
    assert f["program"] == 1 and f["label"] == "seed=1"
    for key, tag in (("nominal", "nominal"), ("push", "push10")):
        strip = os.path.join(out, f[key]["filmstrip"])
        assert os.path.isfile(strip) and f"sac_seed1_{tag}_return" in strip
        assert os.path.isfile(os.path.join(out, f[key]["video"]))
    text = "\n".join(markdown.render_filmstrip_section({"sac": {"filmstrips": f}}))
    assert f"![sac push]({f['push']['filmstrip']})" in text and f"![sac nominal]({f['nominal']['filmstrip']})" in text


@pytest.mark.parametrize("name", ["hopper", "halfcheetah", "ant", "humanoid"])
def test_every_gymnasium_task_renders_from_its_tracking_camera(name, gl):
    """Each task's own model draws from its "track" camera: two states a body apart give two different,
    non-blank frames (no MJX program is compiled: the frames come from qpos/qvel alone)."""
    env = make_env(name)
    m = env.mj_model
    qpos = np.stack([m.qpos0, m.qpos0])
    qpos[1, 2 if name in ("hopper", "halfcheetah") else 7] += 0.6  # planar tasks: the root pitched; Ant, Humanoid: the first hinge bent
    traj = render.Trajectory(qpos, np.zeros((2, m.nv)), np.zeros(1), 0.0, 1, False)
    frames = render.render_frames(m, traj, width=32, height=24, progress=False)
    assert frames.shape == (2, 24, 32, 3) and all(f.std() > 5 for f in frames)
    assert np.abs(frames[0].astype(int) - frames[1].astype(int)).sum() > 0
