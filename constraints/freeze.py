"""Write the exact versions of jaxrl_cc's dependency closure, as installed here, as a pip constraints file.

    pip install -e ".[dev]" && pytest -q && python constraints/freeze.py --extras dev > constraints/cpu.txt

The closure is every distribution reachable from jaxrl_cc's requirements (with the named extras)
through the installed packages' own requirements, markers evaluated for this interpreter; jaxrl_cc
itself is left out. Standard library only (and `packaging`, which pip vendors and setuptools needs).
"""

from __future__ import annotations

import argparse
import platform
import re
import sys
from importlib import metadata

from packaging.requirements import Requirement


def _norm(name: str) -> str:
    return re.sub(r"[-_.]+", "-", name).lower()


def closure(root: str, extras: list[str]) -> dict[str, str]:
    """{normalized name: installed version} of every installed distribution `root[extras]` needs."""
    found: dict[str, str] = {}
    todo = [(root, set(extras))]
    seen: set[tuple[str, frozenset]] = set()
    while todo:
        name, wanted = todo.pop()
        if (_norm(name), frozenset(wanted)) in seen:
            continue
        seen.add((_norm(name), frozenset(wanted)))
        try:
            dist = metadata.distribution(name)
        except metadata.PackageNotFoundError:
            continue  # a requirement whose marker excluded it elsewhere, or an optional one not installed
        if _norm(name) != _norm(root):
            found[_norm(dist.metadata["Name"])] = dist.version
        for text in dist.requires or []:
            req = Requirement(text)
            envs = [{"extra": e} for e in (wanted or {""})]
            if req.marker is None or any(req.marker.evaluate(env) for env in envs):
                todo.append((req.name, set(req.extras)))
    return found


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--extras", nargs="*", default=["dev"])
    args = parser.parse_args()
    pins = closure("jaxrl_cc", args.extras)
    print(f"# jaxrl_cc[{','.join(args.extras)}]: the versions the suite passed with, on Python "
          f"{platform.python_version()} ({sys.platform}, {platform.machine()}); written by constraints/freeze.py")
    for name in sorted(pins):
        print(f"{name}=={pins[name]}")


if __name__ == "__main__":
    main()
