"""Watch a policy: roll it out on an MJX Gymnasium task, render with MuJoCo, write a video and a filmstrip.

    result = jaxrl_cc.runs.policy_io.render_run("runs/sac-default-...", program=0, perturbation="mass", severity=0.5)
    result.video, result.filmstrip, result.episode_return, result.episode_length

Pipeline: `rollout` runs the deterministic policy for up to `num_steps` steps on the MJX
environment (the same physics the agent trained on, optionally under a named perturbation),
one compiled env step and one compiled policy call per step, until the episode ends, keeping
qpos/qvel of every step; the host copies each kept state into
a `mujoco.MjData`, calls `mj_forward`, and renders it with MuJoCo's own OpenGL renderer from
the model's tracking camera ("track"). Perturbations change masses, frictions, gears and
noise, none of which is visible, so the nominal model draws every frame.

Headless OpenGL: `MUJOCO_GL` picks the backend (`egl` when unset; on a CPU machine EGL
runs on Mesa's llvmpipe; `osmesa` is the alternative where EGL is missing, with libosmesa6). The context is created here rather than by `mujoco.Renderer`,
because `mujoco.Renderer` fixes its backend when `mujoco` is first imported, which in this
package happens long before rendering (every environment imports mujoco), so a MUJOCO_GL
chosen later would be ignored. Drawing is the same: `mjv_updateScene`, `mjr_render`,
`mjr_readPixels`, exactly what `mujoco.Renderer.render` calls. When no context can be made
the error names MUJOCO_GL and the system packages to install (`RenderUnavailable`).

Video: MP4 through imageio when an ffmpeg or PyAV plugin is installed (`pip install
imageio-ffmpeg`), otherwise an animated GIF written with Pillow. Filenames carry the episode
return and length, e.g. `sac_seed0_mass0.5_return312.4_length87.gif`.
"""

from __future__ import annotations

import copy
import importlib.util
import os
import re
from collections.abc import Callable
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from jaxrl_cc.common import checks
from jaxrl_cc.envs.perturb import Perturbation, neutral
# Named perturbations by severity (0 is nominal, larger is harder), shared with the evaluator's
# suite; each entry checks its own severity (jaxrl_cc.envs.robustness).
from jaxrl_cc.envs.robustness import PERTURBATIONS

_GL_PACKAGES = {
    "egl": "libegl1 libegl-mesa0 libgl1 libgl1-mesa-dri (Mesa EGL, software llvmpipe on a CPU; "
           "on an NVIDIA GPU the driver's libEGL_nvidia.so)",
    "osmesa": "libosmesa6",
    "glfw": "libglfw3 and a display (DISPLAY); use MUJOCO_GL=egl for headless machines",
    "glx": "libgl1 libglx-mesa0 and a display (DISPLAY); use MUJOCO_GL=egl for headless machines",
}


class RenderUnavailable(RuntimeError):
    """No OpenGL context could be created (headless machine without EGL/OSMesa libraries)."""


def make_perturbation(name: str | None, severity: float = 0.0) -> Perturbation | None:
    """The named perturbation at `severity`; None for no perturbation (`None` or "none")."""
    if name is None or name == "none":
        return None
    if name not in PERTURBATIONS:
        raise ValueError(f"unknown perturbation {name!r}; allowed: {', '.join(PERTURBATIONS)}")
    severity = float(severity)
    if not np.isfinite(severity):
        raise ValueError(f"severity must be finite, got {severity!r}")
    pert = PERTURBATIONS[name](severity)
    pert = jax.tree.map(lambda x: jnp.float32(x), pert)
    try:
        return pert.validate()
    except ValueError as err:
        raise ValueError(f"perturbation {name!r} at severity {severity:g} is invalid: {err}") from None


# ------------------------------------------------------------------ rollout (device)
class Trajectory(NamedTuple):
    qpos: np.ndarray  # [T + 1, nq] from the reset state to the last kept step
    qvel: np.ndarray  # [T + 1, nv]
    rewards: np.ndarray  # [T] rewards of the episode's steps
    episode_return: float
    episode_length: int  # T: steps until terminated/truncated, or num_steps
    terminated: bool  # the episode ended by falling, not by time


def _reset(env: Any, key: jax.Array, perturbation: Perturbation) -> Any:
    return env.reset(key, perturbation)


def _act(policy: Callable[[jax.Array], jax.Array], obs: jax.Array) -> jax.Array:
    return policy(obs)


_reset_jit = jax.jit(_reset, static_argnums=0)
_act_jit = jax.jit(_act)


def rollout(env: Any, policy: Callable[[jax.Array], jax.Array], key: jax.Array, num_steps: int,
            perturbation: Perturbation) -> dict[str, np.ndarray]:
    """Up to `num_steps` steps of `policy(obs) -> action` from `env.reset(key, perturbation)`, stepped from the host.

    Each step is one call of `env.step` (on Walker2d its own compiled step program, the one every
    caller with unbatched states of these shapes shares) and one compiled call of `policy` (a
    `jax.tree_util.Partial`). The loop ends with the step that terminates or truncates the episode,
    or after `num_steps`. Returns host arrays: qpos [T + 1, nq] and qvel [T + 1, nv] (the start state
    first), reward, terminated and truncated [T], with T <= num_steps.
    """
    # committed to the device, as every state a step returns is: one compiled step for the whole episode
    state = jax.device_put(_reset_jit(env, key, perturbation), jax.devices()[0])
    kept = [(state.data.qpos, state.data.qvel)]
    steps = []
    for _ in range(num_steps):
        state = env.step(state, _act_jit(policy, state.obs))
        kept.append((state.data.qpos, state.data.qvel))
        steps.append((state.reward, state.terminated, state.truncated))
        if float(state.terminated) or float(state.truncated):  # the episode's last step (read, no op dispatched)
            break
    (qpos, qvel), (reward, terminated, truncated) = (map(np.stack, zip(*jax.device_get(x))) for x in (kept, steps))
    return {"qpos": qpos, "qvel": qvel, "reward": reward, "terminated": terminated, "truncated": truncated}


def run_episode(env: Any, policy: Callable[[jax.Array], jax.Array], num_steps: int = 1000, seed: int = 0,
                perturbation: Perturbation | None = None) -> Trajectory:
    """One episode of `rollout` (at most `num_steps` steps) as a `Trajectory` of host arrays.

    `policy` may be a `jax.tree_util.Partial` (as `policy_io.load_policy` returns): its
    parameters are then arguments of the compiled policy call, which is reused for every policy
    of the same shapes, nominal and under every perturbation.
    """
    if isinstance(num_steps, bool) or not isinstance(num_steps, int) or num_steps < 1:
        raise ValueError(f"num_steps must be a positive int, got {num_steps!r}")
    if not isinstance(policy, jax.tree_util.Partial):
        policy = jax.tree_util.Partial(policy)  # a plain function: compiled once per function object
    # Nominal runs under the neutral perturbation: the same numbers as none (multiplications by 1,
    # added zeros) and one step program for nominal and perturbed rollouts alike.
    pert = neutral() if perturbation is None else jax.tree.map(jnp.float32, perturbation)
    out = rollout(env, policy, jax.random.PRNGKey(seed), num_steps, pert)
    rewards = out["reward"]
    return Trajectory(qpos=out["qpos"], qvel=out["qvel"], rewards=rewards, episode_return=float(rewards.sum()),
                      episode_length=len(rewards), terminated=bool(out["terminated"][-1] > 0))


# ------------------------------------------------------------------ rendering (host, OpenGL)
def gl_backend() -> str:
    """The OpenGL backend to use: `MUJOCO_GL`, or `egl` when unset (headless default).

    The variable is read, not set: a child process that inherited MUJOCO_GL=egl would
    pick EGL when importing mujoco, and `import mujoco` fails outright where that is broken.
    """
    backend = (os.environ.get("MUJOCO_GL") or "egl").lower().strip()
    if backend not in _GL_PACKAGES:
        raise RenderUnavailable(f"MUJOCO_GL={backend!r} cannot render offscreen here; use one of: "
                                f"{', '.join(_GL_PACKAGES)} (egl for headless machines)")
    return backend


def _gl_context(backend: str, width: int, height: int) -> Any:
    if backend == "egl":
        from mujoco.egl import GLContext
    elif backend == "osmesa":
        from mujoco.osmesa import GLContext
    else:
        from mujoco.glfw import GLContext
    ctx = GLContext(width, height)
    ctx.make_current()
    return ctx


class FrameRenderer:
    """Offscreen MuJoCo renderer of `mj_model` states from a named camera; frames uint8 [H, W, 3].

    Use as a context manager (frees the OpenGL context). Raises `RenderUnavailable` with
    the fix when no OpenGL context can be made.
    """

    def __init__(self, mj_model: Any, width: int = 480, height: int = 480, camera: str = "track"):
        import mujoco

        for name, v in (("width", width), ("height", height)):
            checks.check(name, v, "pixels")
        self._mujoco = mujoco
        self.model = copy.copy(mj_model)  # the framebuffer size below must not change the caller's model
        # the offscreen framebuffer must hold the image (the XML's default is 640x480)
        self.model.vis.global_.offwidth = max(width, self.model.vis.global_.offwidth)
        self.model.vis.global_.offheight = max(height, self.model.vis.global_.offheight)
        self.width, self.height = width, height
        cam_id = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_CAMERA, camera)
        if cam_id < 0:
            names = [self.model.camera(i).name for i in range(self.model.ncam)]
            raise ValueError(f"camera {camera!r} not in the model; cameras: {names}")
        self.data = mujoco.MjData(self.model)
        self.camera = mujoco.MjvCamera()
        self.camera.type = mujoco.mjtCamera.mjCAMERA_FIXED
        self.camera.fixedcamid = cam_id
        self.option = mujoco.MjvOption()
        self.scene = mujoco.MjvScene(self.model, maxgeom=1000)
        self.rect = mujoco.MjrRect(0, 0, width, height)
        backend = gl_backend()
        self._ctx = self._mjr = None
        try:
            self._ctx = _gl_context(backend, width, height)
            self._mjr = mujoco.MjrContext(self.model, mujoco.mjtFontScale.mjFONTSCALE_150.value)
        except Exception as err:  # noqa: BLE001 - every backend fails differently (ImportError, RuntimeError, FatalError...)
            self.close()
            raise RenderUnavailable(
                f"could not create an OpenGL context with MUJOCO_GL={backend} "
                f"({type(err).__name__}: {err}). Install the system packages: apt-get install "
                f"{_GL_PACKAGES[backend]}; or set MUJOCO_GL to another backend (egl, osmesa) before starting Python."
            ) from err
        mujoco.mjr_setBuffer(mujoco.mjtFramebuffer.mjFB_OFFSCREEN.value, self._mjr)
        self._pixels = np.empty((height, width, 3), np.uint8)

    def render(self, qpos: np.ndarray, qvel: np.ndarray) -> np.ndarray:
        """One frame of the state (qpos [nq], qvel [nv]): a new uint8 array [H, W, 3]."""
        mj = self._mujoco
        self.data.qpos[:] = qpos
        self.data.qvel[:] = qvel
        mj.mj_forward(self.model, self.data)
        self._ctx.make_current()
        mj.mjv_updateScene(self.model, self.data, self.option, None, self.camera, mj.mjtCatBit.mjCAT_ALL.value,
                           self.scene)
        mj.mjr_render(self.rect, self.scene, self._mjr)
        mj.mjr_readPixels(self._pixels, None, self.rect, self._mjr)
        return np.flipud(self._pixels).copy()  # OpenGL's origin is the bottom-left corner

    def close(self) -> None:
        if self._mjr is not None:
            self._mjr.free()
            self._mjr = None
        if self._ctx is not None:
            self._ctx.free()
            self._ctx = None

    def __enter__(self) -> "FrameRenderer":
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()


def check_rendering(width: int = 16, height: int = 16) -> None:
    """Raise `RenderUnavailable` (with the packages to install) if no OpenGL context can be made."""
    import mujoco

    from jaxrl_cc.envs.walker2d import gymnasium_xml_path

    model = mujoco.MjModel.from_xml_path(gymnasium_xml_path())
    with FrameRenderer(model, width, height):
        pass


def render_frames(mj_model: Any, traj: Trajectory, width: int = 480, height: int = 480, frame_every: int = 1,
                  progress: bool = True, camera: str = "track") -> np.ndarray:
    """Frames uint8 [F, H, W, 3] of every `frame_every`-th state of `traj` (the first and last always)."""
    idx = frame_indices(len(traj.qpos), frame_every)
    frames = np.empty((len(idx), height, width, 3), np.uint8)
    from rich.console import Console
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn

    columns = [TextColumn("[bold]rendering"), BarColumn(), MofNCompleteColumn(), TextColumn("frames"),
               TimeElapsedColumn(), TextColumn("ETA"), TimeRemainingColumn()]
    with FrameRenderer(mj_model, width, height, camera) as r, \
            Progress(*columns, console=Console(stderr=True), disable=not progress) as bar:
        task = bar.add_task("render", total=len(idx))
        for i, t in enumerate(idx):
            frames[i] = r.render(traj.qpos[t], traj.qvel[t])
            bar.advance(task)
    return frames


def frame_indices(num_states: int, every: int) -> np.ndarray:
    if isinstance(every, bool) or not isinstance(every, int) or every < 1:
        raise ValueError(f"frame_every must be a positive int, got {every!r}")
    idx = np.arange(0, num_states, every)
    return idx if idx[-1] == num_states - 1 else np.append(idx, num_states - 1)


# ------------------------------------------------------------------ files
def video_writer() -> str:
    """`mp4` when imageio can encode MP4 here (imageio-ffmpeg or PyAV installed), else `gif`."""
    has = importlib.util.find_spec
    return "mp4" if has("imageio") and (has("imageio_ffmpeg") or has("av")) else "gif"


def write_video(path_stem: str, frames: np.ndarray, fps: float) -> str:
    """Write frames [F, H, W, 3] as `path_stem.mp4` (or `.gif` without an encoder); returns the path."""
    if video_writer() == "mp4":
        import imageio.v2 as imageio

        path = path_stem + ".mp4"
        # H.264 (yuv420p) needs even sizes: pad odd ones by one edge pixel rather than let
        # imageio resize to a multiple of 16 (macro_block_size=1 turns its resizing off)
        h, w = frames.shape[1:3]
        frames = np.pad(frames, ((0, 0), (0, h % 2), (0, w % 2), (0, 0)), mode="edge")
        kwargs = {"macro_block_size": 1} if importlib.util.find_spec("imageio_ffmpeg") else {}
        imageio.mimwrite(path, list(frames), fps=fps, **kwargs)
        return path
    from PIL import Image

    path = path_stem + ".gif"
    images = [Image.fromarray(f) for f in frames]
    images[0].save(path, save_all=True, append_images=images[1:], duration=max(20, round(1000 / fps)), loop=0)
    return path


def write_filmstrip(path: str, frames: np.ndarray, times: np.ndarray, caption: str, num_frames: int = 8) -> str:
    """PNG of `num_frames` evenly spaced frames side by side, each labelled with its time, under `caption`."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    pick = np.unique(np.linspace(0, len(frames) - 1, min(num_frames, len(frames))).round().astype(int))
    h, w = frames.shape[1:3]
    fig, axes = plt.subplots(1, len(pick), figsize=(1.6 * len(pick) * w / h, 2.0), squeeze=False)
    for ax, i in zip(axes[0], pick):
        ax.imshow(frames[i])
        ax.set_title(f"t={times[i]:.2f} s", fontsize=7)
        ax.axis("off")
    fig.suptitle(caption, fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=150)
    plt.close(fig)
    return path


# ------------------------------------------------------------------ one call
class RenderResult(NamedTuple):
    video: str  # path of the .mp4 (or .gif)
    filmstrip: str  # path of the .png
    episode_return: float
    episode_length: int
    terminated: bool
    frames: np.ndarray  # [F, H, W, 3] uint8, as written to the video


def _slug(text: str) -> str:
    return re.sub(r"[^A-Za-z0-9._+-]+", "", text.replace("=", "").replace(",", "_"))


def render_policy(
    policy: Callable[[jax.Array], jax.Array],
    env: Any,
    out_dir: str,
    name: str = "policy",
    perturbation: str | None = None,
    severity: float = 0.0,
    num_steps: int = 1000,
    width: int = 480,
    height: int = 480,
    frame_every: int = 4,
    filmstrip_frames: int = 8,
    seed: int = 0,
    progress: bool = True,
) -> RenderResult:
    """Roll out `policy(obs) -> action` on `env` (a Gymnasium MuJoCo task), render it, write video + filmstrip under `out_dir`.

    `frame_every` keeps every k-th env step (Walker2d's env.dt = 8 ms: 4 gives 31 fps in real time).
    Files are named `{name}_{perturbation}{severity}_return{R:.1f}_length{L}.{mp4|gif,png}`.
    """
    if not hasattr(env, "mj_model"):
        raise ValueError(f"rendering needs a MuJoCo environment (a Gymnasium task such as walker2d); got {type(env).__name__}")
    from rich.console import Console

    pert = make_perturbation(perturbation, severity)
    console = Console(quiet=not progress, stderr=True)
    with console.status(f"simulating {num_steps} steps on MJX (compiling on first use)"):
        traj = run_episode(env, policy, num_steps, seed, pert)
    frames = render_frames(env.mj_model, traj, width, height, frame_every, progress)
    idx = frame_indices(len(traj.qpos), frame_every)
    tag = "nominal" if pert is None else f"{perturbation}{float(severity):g}"
    stem = _slug(f"{name}_{tag}_return{traj.episode_return:.1f}_length{traj.episode_length}")
    os.makedirs(out_dir, exist_ok=True)
    base = os.path.join(out_dir, stem)
    video = write_video(base, frames, fps=1.0 / (env.dt * frame_every))
    end = "fell" if traj.terminated else "did not fall"
    caption = (f"{name} | {tag if pert is None else f'{perturbation} severity {float(severity):g}'} | "
               f"return {traj.episode_return:.1f}, length {traj.episode_length} steps ({end})")
    strip = write_filmstrip(base + ".png", frames, idx * env.dt, caption, filmstrip_frames)
    return RenderResult(video, strip, traj.episode_return, traj.episode_length, traj.terminated, frames)
