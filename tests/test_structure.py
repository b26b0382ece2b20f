"""The package's shape, checked: the layers import only downward, no import cycle inside jaxrl_cc, no
function over 80 lines, no module of the run layer over 300, no manipulation of the import path. Read
from the source (AST), nothing imported or compiled."""

from __future__ import annotations

import ast
import pathlib

ROOT = pathlib.Path(__file__).resolve().parents[1]
PACKAGE = ROOT / "jaxrl_cc"
MAX_FUNCTION_LINES = 80


def _modules() -> dict[str, pathlib.Path]:
    out = {}
    for path in PACKAGE.rglob("*.py"):
        name = ".".join(path.relative_to(ROOT).with_suffix("").parts)
        out[name.removesuffix(".__init__")] = path
    return out


def _imports(path: pathlib.Path, modules: dict[str, pathlib.Path]) -> set[str]:
    """The jaxrl_cc modules `path` imports, at module level or inside functions."""
    found = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            found |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module:
            found.add(node.module)
            found |= {f"{node.module}.{a.name}" for a in node.names}
    return {m for m in found if m in modules}


# The layers, bottom up: a module may import its own layer's and the layers below (README: Layout).
LAYERS = (("common",), ("envs", "deploy"), ("algos",), ("training",), ("evaluation",), ("runs",), ("cli",),
          ("study",), ("bench",))
MAX_RUN_MODULE_LINES = 300


def _layer(module: str) -> int:
    parts = module.split(".")
    if len(parts) == 1:
        return -1  # jaxrl_cc/__init__.py: the CPU workaround, from common
    for i, names in enumerate(LAYERS):
        if parts[1] in names:
            return i
    raise AssertionError(f"{module} belongs to no layer: put it in one of {[n for layer in LAYERS for n in layer]}")


def test_every_import_points_down_the_layers():
    modules = _modules()
    up = [f"{m} -> {d}" for m, p in sorted(modules.items()) for d in sorted(_imports(p, modules))
          if _layer(d) > max(_layer(m), 0)]
    assert not up, "imports that point up the layers: " + "; ".join(up)
    root = sorted(p.name for p in PACKAGE.glob("*.py"))
    assert root == ["__init__.py", "cli.py"], f"modules at the package root: {root} (each belongs to a layer's folder)"
    assert _layer("jaxrl_cc.runs.runner") > _layer("jaxrl_cc.training.train")  # the rule is read (can fail)


def test_no_module_of_the_run_layer_is_over_300_lines():
    long = {p.name: n for p in (PACKAGE / "runs").glob("*.py")
            if (n := len(p.read_text().splitlines())) > MAX_RUN_MODULE_LINES}
    assert not long, long


def test_every_subpackage_says_what_it_holds_and_may_import():
    for init in sorted(PACKAGE.glob("*/__init__.py")):
        doc = ast.get_docstring(ast.parse(init.read_text())) or ""
        assert len(doc.splitlines()) >= 2 and "mport" in doc.splitlines()[1], f"{init.relative_to(ROOT)}: {doc[:80]!r}"


def test_no_import_cycle_inside_the_package():
    modules = _modules()
    graph = {m: _imports(p, modules) - {m} for m, p in modules.items()}
    state, stack, cycles = {}, [], []

    def visit(u):
        state[u] = "open"
        stack.append(u)
        for v in sorted(graph[u]):
            if state.get(v) == "open":
                cycles.append(" -> ".join(stack[stack.index(v):] + [v]))
            elif v not in state:
                visit(v)
        stack.pop()
        state[u] = "done"

    for m in sorted(graph):
        if m not in state:
            visit(m)
    assert not cycles, "import cycles: " + "; ".join(cycles)
    assert "jaxrl_cc.runs.runner" in graph["jaxrl_cc.study.interface"]  # the graph is read (a check that can fail)


def test_no_function_is_longer_than_a_screen_or_two():
    long = []
    for path in sorted(PACKAGE.rglob("*.py")):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                lines = node.end_lineno - node.lineno + 1
                if lines > MAX_FUNCTION_LINES:
                    long.append(f"{path.relative_to(ROOT)}:{node.lineno} {node.name} ({lines} lines)")
    assert not long, "functions over 80 lines: " + "; ".join(long)


def test_no_sys_path_manipulation_anywhere():
    files = [*PACKAGE.rglob("*.py"), *(ROOT / "experiments").glob("*.py"), *(ROOT / "tests").glob("*.py")]
    marker = "sys." + "path"  # this file names it without using it
    offenders = [str(p.relative_to(ROOT)) for p in sorted(files) if marker in p.read_text()]
    assert not offenders, offenders


def test_scripts_are_thin():
    """experiments/ holds argument parsing and one library call per script: at most 20% of the lines."""
    lines = {d: sum(len(p.read_text().splitlines()) for p in (ROOT / d).rglob("*.py")) for d in ("jaxrl_cc", "experiments")}
    assert lines["experiments"] <= 0.2 * (lines["experiments"] + lines["jaxrl_cc"]), lines
