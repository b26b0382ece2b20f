"""The file actions a GPU stage runs before and after its process (`jaxrl_cc.bench.stages.Step`).

Each is `ACTIONS[name](context, *arguments)`, standard library only. An action may return environment
variables for its step's process, and raises `Skip` when the step cannot run (its reason is printed).
"""

from __future__ import annotations

import glob
import hashlib
import importlib.util
import os
import shutil
import subprocess
import sys
import tarfile
import time
from collections.abc import Callable
from dataclasses import dataclass

STUDY_ROOT, STUDY_TGZ = "runs/compare", ".study.tgz"  # the study's runs, and their carried archive
WARP_WHEEL = "/tmp/warp_lang-1.18.0-py3-none-manylinux_2_28_x86_64.whl"
WARP_PARTS = (".warp1", ".warp2", ".warp3")  # the wheel split in three (split -b 50000000); .warp3/sha256 its hash
SITE = "/tmp/site"  # where the launcher's shell installs the carried wheels
H100_MIB = 81559  # an H100's memory: a soak on a larger card keeps to JAX's default 75% of it


class Skip(Exception):
    """The step cannot run (the message says why); the launcher goes on with the next one."""


@dataclass(frozen=True)
class Context:
    """What an action sees: the output folder and the seconds left before the deadline."""

    out: str
    left: Callable[[], float]


def rm(ctx: Context, path: str) -> None:
    """Remove `path` (a folder or a file) where it exists."""
    if os.path.isdir(path):
        shutil.rmtree(path, ignore_errors=True)
    elif os.path.lexists(path):
        os.remove(path)


def mkdir(ctx: Context, path: str) -> None:
    os.makedirs(path, exist_ok=True)


def copy(ctx: Context, src: str, dst: str) -> None:
    """Copy `src` to `dst` (a folder where it ends with /) through a temporary name, where `src` exists."""
    if os.path.isfile(src):
        dst = os.path.join(dst, os.path.basename(src)) if dst.endswith("/") else dst
        shutil.copyfile(src, dst + ".tmp")
        os.replace(dst + ".tmp", dst)


def join_logs(ctx: Context, pattern: str, dst: str) -> None:
    """The files matching `pattern` in one file `dst` (a command hands back few files), each under a header."""
    with open(dst, "w") as f:
        for path in sorted(glob.glob(pattern)):
            with open(path, errors="replace") as part:
                f.write(f"===== {path}\n" + "".join(line for line in part if "cuda_timer" not in line))


def unpack_study(ctx: Context) -> None:
    """The runs of earlier train_* commands, carried as .study.tgz, where runs/compare is not there yet."""
    if os.path.isfile(STUDY_TGZ) and not os.path.isdir(STUDY_ROOT):
        with tarfile.open(STUDY_TGZ) as tar:
            tar.extractall(".", filter="data")


def pack_study(ctx: Context) -> None:
    """runs/compare as $OUT/study.tgz (TensorBoard events left out), for the next command to carry."""
    def keep(info: tarfile.TarInfo) -> tarfile.TarInfo | None:
        return None if "tb" in info.name.split("/")[1:] else info
    if os.path.isdir(STUDY_ROOT):
        with tarfile.open(os.path.join(ctx.out, "study.tgz"), "w:gz") as tar:
            tar.add(STUDY_ROOT, filter=keep)


def gl(ctx: Context) -> dict[str, str]:
    """Unpack the GL/EGL loaders carried in .gl (headless rendering for the filmstrips); the EGL vendor file."""
    debs = sorted(glob.glob(".gl/*.deb"))
    for deb in debs:
        subprocess.run(["dpkg", "-x", deb, "/"], check=False)
    if debs:
        subprocess.run(["ldconfig"], check=False)
    vendor = os.environ.get("__EGL_VENDOR_LIBRARY_FILENAMES", "/usr/local/nvidia/share/glvnd/egl_vendor.d/10_nvidia.json")
    return {"__EGL_VENDOR_LIBRARY_FILENAMES": vendor} if os.path.isfile(vendor) else {}


def h100_memory(ctx: Context) -> dict[str, str]:
    """XLA_PYTHON_CLIENT_MEM_FRACTION for a soak on a card other than an H100: the memory JAX takes on an H100,
    so the soak still answers "fits on one H100" (the soak's JSON records it); nothing where it is set or on an H100."""
    if os.environ.get("XLA_PYTHON_CLIENT_MEM_FRACTION") or not shutil.which("nvidia-smi"):
        return {}
    query = subprocess.run(["nvidia-smi", "--query-gpu=name,memory.total", "--format=csv,noheader,nounits"],
                           capture_output=True, text=True, check=False).stdout.splitlines()
    if not query or "H100" in query[0]:
        return {}
    total = float(query[0].rsplit(",", 1)[1])
    return {"XLA_PYTHON_CLIENT_MEM_FRACTION": str(round(0.75 * H100_MIB / total, 4))}


def install_warp(ctx: Context) -> None:
    """warp-lang from the three parts carried to one warm machine: joined, its sha256 checked, installed once."""
    if importlib.util.find_spec("warp") is not None:
        return
    parts = [p for d in WARP_PARTS for p in sorted(glob.glob(f"{d}/part*"))]
    if not parts or not all(glob.glob(f"{d}/part*") for d in WARP_PARTS):
        raise Skip(f"warp-lang's parts missing: {' '.join(WARP_PARTS)} each need part* files")
    digest = hashlib.sha256()
    with open(WARP_WHEEL, "wb") as wheel:
        for p in parts:
            with open(p, "rb") as f:
                data = f.read()
            wheel.write(data)
            digest.update(data)
    with open(f"{WARP_PARTS[-1]}/sha256") as f:
        if digest.hexdigest() != f.read().split()[0]:
            raise Skip("warp-lang's joined wheel does not match .warp3/sha256")
    pip = [sys.executable, "-m", "pip", "install", "-q", "--no-index", "--no-deps", "--no-compile", "--no-cache-dir",
           "--target", SITE, WARP_WHEEL]
    if subprocess.run(pip, check=False).returncode:
        raise Skip("warp-lang's wheel did not install")


def watch(ctx: Context, folder: str, *names: str) -> None:
    """Copy `names` from `folder` into $OUT every 5 s until the detached process there (its pid file) ends or
    the deadline is 5 s away."""
    if not os.path.isdir(folder):
        raise Skip(f"nothing to watch: no {folder} on this machine")
    while True:
        for name in names:
            copy(ctx, os.path.join(folder, name), os.path.join(ctx.out, name))
        if not alive(os.path.join(folder, "pid")):
            print(f"watch: the process of {folder} has ended")
            return
        if ctx.left() <= 5:
            print(f"watch: deadline, the process of {folder} still runs")
            return
        time.sleep(5)


def alive(pid_file: str) -> bool:
    """Whether the process whose id `pid_file` holds still runs (not a zombie)."""
    try:
        with open(pid_file) as f, open(f"/proc/{int(f.read())}/stat") as stat:
            return stat.read().rsplit(")", 1)[1].split()[0] != "Z"
    except (OSError, ValueError, IndexError):
        return False


ACTIONS: dict[str, Callable[..., dict[str, str] | None]] = {f.__name__: f for f in (
    rm, mkdir, copy, join_logs, unpack_study, pack_study, gl, h100_memory, install_warp, watch)}
