"""The layers of the tree, as import contracts read from the source (issue 28): what may import
what.  Every import counts, at module level or inside a function, except those under ``if
TYPE_CHECKING:`` (annotations only, never run).

* ``planning`` imports nothing of ``gcs``, ``sitl`` or ``wire``, nor asyncio, MAVSDK, Textual or
  aiofiles; and its modules import each other without a cycle.
* ``sitl`` imports nothing of ``gcs``; ``wire`` nothing of ``gcs``, ``sitl`` or ``planning``.
* Only the link room imports ``mavsdk``, and there only the fleet (``fleet_link``), one vehicle
  (``vehicle_link``) and MAVSDK's process-wide side (``mavsdk_runtime``).
* Inside ``gcs``, the rooms: only the sim room (``gcs/sim``) imports ``sitl``; only the TUI
  imports Textual; the link room imports none of the rooms that fly, run, record or show a
  flight; the flight room none of those that run or show one (runs, rehearsal, sim, cli, tui).
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("planning", "gcs", "sitl", "wire")


def _module_name(path: Path, root: Path = ROOT) -> str:
    parts = list(path.relative_to(root).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _is_type_checking(test: ast.expr) -> bool:
    return (isinstance(test, ast.Name) and test.id == "TYPE_CHECKING") or (
        isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING")


def imports_of(path: Path, root: Path = ROOT) -> set[str]:
    """The absolute names a module under ``root`` imports when it runs (relative imports
    resolved; a ``from X import y`` counts as X, and as X.y where that is a module of the tree)."""
    tree = ast.parse(path.read_text())
    me = _module_name(path, root)
    package = me if path.name == "__init__.py" else me.rpartition(".")[0]
    out: set[str] = set()

    def visit(node: ast.AST) -> None:
        for child in ast.iter_child_nodes(node):
            if isinstance(child, ast.If) and _is_type_checking(child.test):
                for sub in child.orelse:
                    visit(sub)
                continue
            if isinstance(child, ast.Import):
                out.update(a.name for a in child.names)
            elif isinstance(child, ast.ImportFrom):
                if child.level:
                    base = package.split(".")
                    base = base[: len(base) - (child.level - 1)]
                    mod = ".".join([*base, child.module] if child.module else base)
                else:
                    mod = child.module or ""
                out.add(mod)
                for a in child.names:
                    if (root / Path(*f"{mod}.{a.name}".split("."))).with_suffix(".py").is_file():
                        out.add(f"{mod}.{a.name}")
            visit(child)

    visit(tree)
    return out


def _modules(package: str) -> dict[str, Path]:
    return {_module_name(p): p for p in sorted((ROOT / package).rglob("*.py"))}


def _violations(package: str, forbidden: tuple[str, ...]) -> list[str]:
    bad = []
    for name, path in _modules(package).items():
        for imp in sorted(imports_of(path)):
            if any(imp == f or imp.startswith(f + ".") for f in forbidden):
                bad.append(f"{name} imports {imp}")
    return bad


@pytest.mark.parametrize("package, forbidden", [
    ("planning", ("gcs", "sitl", "wire", "asyncio", "mavsdk", "textual", "aiofiles")),
    ("sitl", ("gcs",)),
    ("wire", ("gcs", "sitl", "planning")),
])
def test_a_layer_imports_nothing_above_it(package, forbidden):
    assert _violations(package, forbidden) == []


ROOMS_ABOVE_LINK = ("flight", "runs", "records", "rehearsal", "plan", "sim", "cli", "tui")
ROOMS_ABOVE_FLIGHT = ("runs", "rehearsal", "sim", "cli", "tui")


def _room_violations(room: str, forbidden: tuple[str, ...]) -> list[str]:
    return [v for v in _violations("gcs", tuple(f"gcs.{r}" for r in forbidden)) if v.startswith(f"gcs.{room}.")]


def test_the_rooms_of_the_gcs_import_only_downward():
    assert _room_violations("link", ROOMS_ABOVE_LINK) == []
    assert _room_violations("flight", ROOMS_ABOVE_FLIGHT) == []
    outside_sim = [v for v in _violations("gcs", ("sitl",)) if not v.startswith("gcs.sim.")]
    assert outside_sim == [], "only gcs/sim may import the simulator"
    outside_tui = [v for v in _violations("gcs", ("textual",)) if not v.startswith("gcs.tui.")]
    assert outside_tui == []


def test_every_module_of_the_gcs_lives_in_a_room():
    # beside the rooms, only what every room shares: the exit codes and the task scope
    loose = sorted(n for n in _modules("gcs") if n.count(".") == 1 and not (ROOT / Path(*n.split("."))).is_dir())
    assert loose == ["gcs.exit_codes", "gcs.tasks"]


def test_only_the_link_imports_mavsdk():
    users = sorted(name for pkg in PACKAGES for name, path in _modules(pkg).items()
                   if any(i == "mavsdk" or i.startswith("mavsdk.") for i in imports_of(path)))
    assert users == ["gcs.link.fleet_link", "gcs.link.mavsdk_runtime", "gcs.link.vehicle_link"]


def find_cycle(graph: dict[str, set[str]]) -> list[str] | None:
    """One import cycle of ``graph`` (module -> modules it imports), as the modules around it, or None."""
    state: dict[str, int] = {}
    stack: list[str] = []

    def dfs(n: str) -> list[str] | None:
        state[n] = 1
        stack.append(n)
        for m in sorted(graph.get(n, ())):
            if state.get(m) == 1:
                return stack[stack.index(m):] + [m]
            if m not in state and (found := dfs(m)):
                return found
        stack.pop()
        state[n] = 2
        return None

    for n in sorted(graph):
        if n not in state and (found := dfs(n)):
            return found
    return None


def test_planning_imports_without_a_cycle():
    mods = _modules("planning")
    graph = {n: {i for i in imports_of(p) if i in mods and i != n} for n, p in mods.items()}
    graph["planning"] = set()  # the package's __init__ names its modules for users, not for them
    cycle = find_cycle(graph)
    assert cycle is None, "planning imports in a cycle: " + " -> ".join(cycle)


def test_the_contract_reader_sees_a_lazy_import_and_a_cycle(tmp_path):
    """The reader itself: an import inside a function counts, one under TYPE_CHECKING does not,
    and a two-module cycle is found."""
    (tmp_path / "planning").mkdir()
    (tmp_path / "planning" / "mission.py").write_text("")
    src = tmp_path / "planning" / "probe.py"
    src.write_text("from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n    import mavsdk\n"
                   "def f():\n    from gcs import executor\n    from . import mission\n")
    assert imports_of(src, tmp_path) == {"typing", "gcs", "planning", "planning.mission"}
    assert find_cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}}) == ["a", "b", "c", "a"]
    assert find_cycle({"a": {"b"}, "b": set()}) is None
