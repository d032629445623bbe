"""The import structure (issue 13): no circles, a model that depends on nothing, no private imports.

Imports are read with :mod:`ast`, not by importing, so a cycle hidden behind a
deferred import is found too.  Every import counts, wherever it stands: at the
top of a module, under ``if TYPE_CHECKING:``, and inside a function (a
deferred import is still a dependency; deferring it only hides a circle from
the interpreter, not from the next reader).  Relative imports are resolved;
``from pkg import name`` is an import of ``pkg.name`` when that is a module of
ours, else of ``pkg``.

The module graph: one node per module (a package's ``__init__`` is the
package).  The package graph: one node per package, holding its modules:
``gcs_planner`` (its top level: the core that every package may use: model,
geo, errors, settings, scenario, MAVLink numbers, text), ``gcs_planner.planning``,
``.mavlink``, ``.tracks``, ``.config``, ``.exports``, ``.app``, ``.sim``,
``.tools``; except the modules of ``sitl/``, which are each their own node: the
SITL's settings are a leaf that the planner's config reads, while the SITL's
command line reads the config, so ``sitl`` as one node would join the two.  The
packages are found on disk, so the test follows any re-arrangement.
"""

from __future__ import annotations

import ast
import sys
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("gcs_planner", "sitl")
FLAT = ("sitl",)  # packages whose own modules are nodes of the package graph one by one
#: gcs_planner modules that may import the built-in SITL: the applications that run it (demo, Monte Carlo).
SITL_USERS = ("gcs_planner.app.demo", "gcs_planner.sim", "gcs_planner.config")


@dataclass(frozen=True, slots=True)
class Import:
    source: str  # importing module
    target: str  # imported module of ours
    name: str | None  # the name imported from it (``from target import name``), None for ``import target``
    where: str  # "module", "type_checking" or "function"
    line: int


def find_modules(root: Path, packages: Iterable[str]) -> dict[str, tuple[Path, bool]]:
    """Dotted module name -> (file, is a package's ``__init__``)."""
    out: dict[str, tuple[Path, bool]] = {}
    for pkg in packages:
        for f in sorted((root / pkg).rglob("*.py")):
            parts = list(f.relative_to(root).with_suffix("").parts)
            is_pkg = parts[-1] == "__init__"
            if is_pkg:
                parts = parts[:-1]
            out[".".join(parts)] = (f, is_pkg)
    return out


def _is_type_checking(node: ast.If) -> bool:
    t = node.test
    return (isinstance(t, ast.Name) and t.id == "TYPE_CHECKING") or (isinstance(t, ast.Attribute) and t.attr == "TYPE_CHECKING")


def find_imports(modules: Mapping[str, tuple[Path, bool]]) -> list[Import]:
    """Every import of one of ``modules`` by another, at any level."""
    found: list[Import] = []

    def ours(name: str) -> str | None:
        while name not in modules:
            if "." not in name:
                return None
            name = name.rpartition(".")[0]
        return name

    for mod, (path, is_pkg) in modules.items():
        package = mod if is_pkg else mod.rpartition(".")[0]

        def visit(node: ast.AST, where: str) -> None:
            for child in ast.iter_child_nodes(node):
                here = where
                if isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef, ast.Lambda)):
                    here = "function"
                elif isinstance(child, ast.If) and _is_type_checking(child) and where == "module":
                    here = "type_checking"
                if isinstance(child, ast.Import):
                    for alias in child.names:
                        target = ours(alias.name)
                        if target is not None and target != mod:
                            found.append(Import(mod, target, None, here, child.lineno))
                elif isinstance(child, ast.ImportFrom):
                    if child.level:
                        base = package.split(".")[: len(package.split(".")) - (child.level - 1)]
                        base_name = ".".join(base + ([child.module] if child.module else []))
                    else:
                        base_name = child.module or ""
                    for alias in child.names:
                        candidate = f"{base_name}.{alias.name}"
                        if candidate in modules:
                            target, name = candidate, None
                        else:
                            target, name = ours(base_name), alias.name
                        if target is not None and target != mod:
                            found.append(Import(mod, target, name, here, child.lineno))
                visit(child, here)

        visit(ast.parse(path.read_text(encoding="utf-8"), filename=str(path)), "module")
    return found


def package_of(module: str, modules: Mapping[str, tuple[Path, bool]], flat: Iterable[str] = FLAT) -> str:
    """The package-graph node of a module (module docstring)."""
    if modules[module][1]:
        return module
    package = module.rpartition(".")[0]
    return module if package in set(flat) else package


def cycles(graph: Mapping[str, Iterable[str]]) -> list[list[str]]:
    """The strongly connected components of more than one node (Tarjan), each sorted."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    out: list[list[str]] = []
    counter = [0]
    sys.setrecursionlimit(max(sys.getrecursionlimit(), 10_000))

    def strong(v: str) -> None:
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on_stack.add(v)
        for w in graph.get(v, ()):
            if w not in index:
                strong(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            strong(v)
    return out


def module_graph(imports: Iterable[Import]) -> dict[str, set[str]]:
    g: dict[str, set[str]] = {}
    for i in imports:
        g.setdefault(i.source, set()).add(i.target)
    return g


def package_graph(imports: Iterable[Import], modules: Mapping[str, tuple[Path, bool]]) -> dict[str, set[str]]:
    g: dict[str, set[str]] = {}
    for i in imports:
        a, b = package_of(i.source, modules), package_of(i.target, modules)
        if a != b:
            g.setdefault(a, set()).add(b)
    return g


def _explain(cycle: list[str], imports: Iterable[Import], node: callable = lambda m: m) -> str:  # type: ignore[valid-type]
    members = set(cycle)
    lines = [f"  {i.source}:{i.line} ({i.where}) imports {i.target}" for i in imports
             if node(i.source) in members and node(i.target) in members and node(i.source) != node(i.target)]
    return " <-> ".join(cycle) + "\n" + "\n".join(sorted(set(lines)))


MODULES = find_modules(ROOT, PACKAGES)
IMPORTS = find_imports(MODULES)


def test_the_walk_sees_the_package() -> None:
    """Guards the test itself: it reads the real files and finds the imports everyone knows of."""
    assert {"gcs_planner.model", "gcs_planner.planning.pipeline", "sitl.sim"} <= set(MODULES)
    edges = {(i.source, i.target) for i in IMPORTS}
    assert ("gcs_planner.planning.pipeline", "gcs_planner.model") in edges
    assert ("sitl.sim", "gcs_planner.mavlink.link") in edges
    assert ("gcs_planner.app.demo", "sitl.sim") in edges  # an import inside a function counts


def test_no_import_circle_between_modules() -> None:
    found = cycles(module_graph(IMPORTS))
    assert not found, "import circles between modules:\n" + "\n".join(_explain(c, IMPORTS) for c in found)


def test_no_import_circle_between_packages() -> None:
    found = cycles(package_graph(IMPORTS, MODULES))
    node = lambda m: package_of(m, MODULES)  # noqa: E731
    assert not found, "import circles between packages:\n" + "\n".join(_explain(c, IMPORTS, node) for c in found)


def _tree(root: Path, files: Mapping[str, str]) -> None:
    for rel, text in files.items():
        f = root / rel
        f.parent.mkdir(parents=True, exist_ok=True)
        f.write_text(text, encoding="utf-8")


def test_the_checker_finds_the_old_simulator_circle(tmp_path: Path) -> None:
    """The circle issue 13 names, gcs_planner.sim -> sitl -> gcs_planner.sim, rebuilt in miniature, is found;
    and a TYPE_CHECKING import and a relative import close a circle as any other does."""
    _tree(tmp_path, {
        "gcs_planner/__init__.py": "",
        "gcs_planner/model.py": "from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n    from .planning.loiter import C\n",
        "gcs_planner/planning/__init__.py": "",
        "gcs_planner/planning/loiter.py": "from ..model import X\n",
        "gcs_planner/sim/__init__.py": "",
        "gcs_planner/sim/montecarlo.py": "from sitl.sim import Simulation\n",
        "sitl/__init__.py": "",
        "sitl/sim.py": "def f():\n    from gcs_planner.sim import montecarlo\n",
    })
    mods = find_modules(tmp_path, PACKAGES)
    imps = find_imports(mods)
    mod_cycles = cycles(module_graph(imps))
    assert ["gcs_planner.model", "gcs_planner.planning.loiter"] in mod_cycles
    assert ["gcs_planner.sim.montecarlo", "sitl.sim"] in mod_cycles  # "from pkg import module" is the module
    assert ["gcs_planner", "gcs_planner.planning"] in cycles(package_graph(imps, mods))  # the core's node
    assert ["gcs_planner.sim", "sitl.sim"] in cycles(package_graph(imps, mods))


def test_only_the_applications_that_run_it_import_the_sitl() -> None:
    """The SITL may use the ground station (its public API and MAVLink link layer); the
    ground station's library does not use the SITL, so the two never form a circle."""
    bad = sorted({f"{i.source}:{i.line}" for i in IMPORTS
                  if i.source.startswith("gcs_planner") and i.target.startswith("sitl")
                  and not any(i.source == u or i.source.startswith(u + ".") for u in SITL_USERS)})
    assert not bad, f"gcs_planner modules importing sitl outside {SITL_USERS}: {bad}"


def test_the_model_imports_nothing_of_ours() -> None:
    """gcs_planner/model.py: the standard library and numpy only (not even under TYPE_CHECKING)."""
    path = ROOT / "gcs_planner" / "model.py"
    allowed = set(sys.stdlib_module_names) | {"numpy", "__future__"}
    bad = []
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            bad += [(node.lineno, a.name) for a in node.names if a.name.split(".")[0] not in allowed]
        elif isinstance(node, ast.ImportFrom):
            if node.level or (node.module or "").split(".")[0] not in allowed:
                bad.append((node.lineno, "." * node.level + (node.module or "")))
    assert not bad, f"model.py imports {bad}"


def test_no_module_imports_another_modules_private_names() -> None:
    """``from ours import _name`` (a name starting with one underscore) between modules of ours."""
    bad = sorted({f"{i.source}:{i.line} imports {i.target}.{i.name}" for i in IMPORTS
                  if i.name is not None and i.name.startswith("_") and not i.name.startswith("__")})
    private_modules = sorted({f"{i.source}:{i.line} imports {i.target}" for i in IMPORTS
                              if any(p.startswith("_") and not p.startswith("__") for p in i.target.split("."))
                              and package_of(i.source, MODULES, ()) != package_of(i.target, MODULES, ())})
    assert not bad and not private_modules, "\n".join(bad + private_modules)


def test_the_models_mission_type_default_is_mavlinks_mission() -> None:
    """model.py cannot import mav_enums: its MissionItem default is the number, checked here."""
    from gcs_planner.mav_enums import MAV_MISSION_TYPE_MISSION
    from gcs_planner.model import MissionItem

    assert MissionItem(seq=0, frame=0, command=16).mission_type == MAV_MISSION_TYPE_MISSION


@pytest.mark.parametrize("name", ["LoiterCircle", "CircleOverlap", "AssignmentResult", "Assignment", "Transition",
                                  "MissionItem", "Geofence", "Plan", "Tracks", "Grouping"])
def test_the_stage_values_are_the_models(name: str) -> None:
    """The old import paths still work and give the model's class (one class, not two)."""
    import importlib

    import gcs_planner.model as model

    where = {"LoiterCircle": "loiter", "CircleOverlap": "loiter", "AssignmentResult": "assign", "Assignment": "assign",
             "Transition": "transition", "MissionItem": "missions", "Geofence": "geofence"}
    cls = getattr(model, name)
    assert cls.__module__ == "gcs_planner.model"
    if name in where:
        assert getattr(importlib.import_module(f"gcs_planner.planning.{where[name]}"), name) is cls


def test_every_name_of_the_public_api_imports_and_is_the_defining_modules() -> None:
    """``from gcs_planner import NAME`` works for every name in ``__all__`` (lazily), and gives
    the object its module defines; the package's own import loads neither pymavlink nor matplotlib."""
    import importlib
    import subprocess

    import gcs_planner

    assert {"build_plan", "load_config", "load_scenario", "Scenario", "Plan", "Tracks", "Link", "MemoryLink",
            "PymavlinkLink", "GcsPlannerError", "__version__"} <= set(gcs_planner.__all__)
    for name in gcs_planner.__all__:
        value = getattr(gcs_planner, name)
        if name != "__version__":
            home = importlib.import_module(gcs_planner._WHERE[name])  # noqa: SLF001 - the table under test
            assert value is getattr(home, name), name
    with pytest.raises(AttributeError):
        gcs_planner.no_such_name  # noqa: B018
    out = subprocess.run([sys.executable, "-c", "import gcs_planner, sys; print(sorted(m for m in ('pymavlink', 'matplotlib') if m in sys.modules))"],
                         capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"


@pytest.mark.parametrize("module", sorted(MODULES))
def test_every_module_exports_what_its_all_lists(module: str) -> None:
    import importlib

    mod = importlib.import_module(module)
    missing = [n for n in getattr(mod, "__all__", ()) if not hasattr(mod, n)]
    assert not missing, f"{module}.__all__ names {missing}, which it does not define"


#: The ground station's mission client and what drives it: the SITL's vehicle side must not reuse them.
GCS_MISSION_CLIENT = ("gcs_planner.mavlink.mission_protocol", "gcs_planner.mavlink.mission_job", "gcs_planner.mavlink.vehicle",
                      "gcs_planner.mavlink.fleet", "gcs_planner.app")
#: sitl modules that play the ground station (test and benchmark helpers), allowed to use the client.
SITL_GCS_SIDE = ("sitl.testing",)


def test_the_sitl_vehicle_side_shares_no_mission_client_code() -> None:
    """Issue 14: the SITL's mission server must not share the ground station's mission client code, or a
    bug in one would be mirrored in the other and a test of the pair could not find it.  Every module of
    ``sitl`` but the ground-station helpers, and everything they import, transitively, stays clear of it."""
    graph = module_graph(IMPORTS)
    assert "gcs_planner.mavlink.mission_protocol" in graph.get("sitl.testing", set()), "guard: the walk sees the helper's import"
    bad = []
    for start in sorted(m for m in MODULES if m.startswith("sitl") and m not in SITL_GCS_SIDE):
        seen, todo = {start}, [start]
        while todo:
            for nxt in graph.get(todo.pop(), ()):
                if nxt in SITL_GCS_SIDE or nxt in seen:
                    continue
                seen.add(nxt)
                todo.append(nxt)
        bad += [f"{start} -> {t}" for t in sorted(seen) if any(t == c or t.startswith(c + ".") for c in GCS_MISSION_CLIENT)]
    assert not bad, "the SITL's vehicle side reaches the ground station's mission client:\n" + "\n".join(bad)
