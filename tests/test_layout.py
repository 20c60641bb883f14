"""The package's layout is its pipeline: each stage subpackage imports only the stages before
it (and the core modules), whether at module level or inside a function, and no two modules
import each other. Also: every old flat module name still imports (``leafsurf.fit``,
``leafsurf.lpy``, ...), and ``import leafsurf`` loads no heavy dependency.
"""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import pytest

PKG = Path(__file__).resolve().parents[1] / "leafsurf"
#: stage -> the stages it may import (besides the core modules and itself)
ALLOWED = {
    "export": set(),
    "scans": set(),
    "fitting": {"scans"},
    "library": {"fitting", "scans", "export"},
    "lsystem": {"library", "export"},
    "canopy": {"lsystem", "library", "export"},
    "data": set(),
}
CORE = {"_errors", "_tol", "_validate", "_atomic", "_limits", "units", "_lazy", "_compat", "data"}


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(PKG.parent).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


def _imports(path: Path) -> set[str]:
    """Every leafsurf module ``path`` imports, anywhere in it, as dotted names."""
    name = _module_name(path)
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    found = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")[: len(package.split(".")) - node.level + 1]
                mod = ".".join(base + ([node.module] if node.module else []))
            else:
                mod = node.module or ""
            if mod.startswith("leafsurf"):
                found.add(mod)
                found.update(f"{mod}.{a.name}" for a in node.names)
        elif isinstance(node, ast.Import):
            found.update(a.name for a in node.names if a.name.startswith("leafsurf"))
    modules = {_module_name(p) for p in PKG.rglob("*.py")}
    return {m for m in found if m in modules and m != name}


def _stage(module: str) -> str:
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else ""


GRAPH = {_module_name(p): _imports(p) for p in PKG.rglob("*.py")}


@pytest.mark.parametrize("module", sorted(m for m in GRAPH if _stage(m) in ALLOWED))
def test_stage_imports_only_earlier_stages(module):
    stage = _stage(module)
    for target in GRAPH[module]:
        other = _stage(target)
        if other == stage or other in CORE or other == "":
            continue
        assert other in ALLOWED[stage], f"{module} imports {target}: {stage} may not import {other}"


def test_core_modules_import_no_stage():
    for module, targets in GRAPH.items():
        if _stage(module) in CORE - {"_compat", "data"}:
            assert all(_stage(t) in CORE | {""} for t in targets), (module, targets)


def test_no_import_cycles():
    """No module reaches itself through imports (lazy ones included); ``__init__`` files that
    only name their submodules lazily are not edges."""
    def deps(m):
        return {t for t in GRAPH[m] if t not in ("leafsurf",) and not t.endswith("_lazy")}

    state: dict[str, int] = {}

    def visit(m, stack):
        state[m] = 1
        for t in deps(m):
            if state.get(t) == 1:
                pytest.fail("import cycle: " + " -> ".join(stack[stack.index(t):] + [t]))
            if t not in state:
                visit(t, stack + [t])
        state[m] = 2

    for m in sorted(GRAPH):
        if m not in state:
            visit(m, [m])


@pytest.mark.parametrize("old", ["fit", "reduce", "triangulation", "midrib", "template",
                                 "library", "instance", "lpy", "plants", "canopy", "light",
                                 "scan", "clean", "export.usd_canopy"])
def test_old_module_names_still_import(old):
    import importlib

    module = importlib.import_module(f"leafsurf.{old}")
    assert module.__name__.startswith("leafsurf.")
    assert module.__spec__.name == module.__name__          # its own spec, not the alias's


def test_import_leafsurf_is_light():
    code = ("import sys, leafsurf, leafsurf.cli; "
            "print(sorted(m for m in sys.modules if m.split('.')[0] in "
            "('numpy', 'scipy', 'numba', 'pxr', 'trimesh', 'matplotlib', 'shapely')))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True).stdout
    assert out.strip() == "[]"


@pytest.mark.parametrize("method", ["lin", "cub"])
def test_a_fit_imports_no_interpolate_or_optimize(tmp_path, method):
    """A fit, LIN or CUB, here of a leaf fitted in its midrib frame (two centre lines, two
    fits), imports neither scipy.interpolate nor scipy.optimize (0.15-0.2 s of start-up
    together: the midrib's spline is leafsurf's own, the LIN fit's linear programs go to
    HiGHS through highspy)."""
    code = ("import sys\nfrom leafsurf.cli import main\n"
            f"rc = main(['fit', 'sample:sugarbeet_ando_2', '--method', {method!r}, "
            f"'--accuracy', '1%', '-o', {str(tmp_path / 'f.json')!r}])\n"
            "print(rc, sorted(m for m in ('scipy.interpolate', 'scipy.optimize') "
            "if m in sys.modules))")
    run = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True)
    assert "midrib frame" in run.stdout and run.stdout.strip().endswith("0 []"), run.stdout


@pytest.mark.parametrize("flag", ["--version", "--help"])
def test_version_and_help_take_under_0_3_s(flag):
    """``leafsurf --version`` and ``--help`` import nothing heavy: the whole process takes
    under 0.3 s of CPU (user + system, the interpreter's start included; CPU rather than wall
    time, which a busy machine inflates), the median of three runs."""
    import os
    import resource
    import statistics

    env = dict(os.environ, PYTHONPATH=os.pathsep.join(
        p for p in (str(PKG.parent), os.environ.get("PYTHONPATH")) if p))

    def cpu_of_one_run() -> float:
        before = resource.getrusage(resource.RUSAGE_CHILDREN)
        subprocess.run([sys.executable, "-m", "leafsurf", flag], capture_output=True,
                       check=True, env=env)
        after = resource.getrusage(resource.RUSAGE_CHILDREN)
        return (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)

    assert statistics.median(cpu_of_one_run() for _ in range(3)) < 0.3
