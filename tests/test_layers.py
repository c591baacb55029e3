"""The layer rules of docs/architecture.md §1, enforced over the source's import statements."""

from __future__ import annotations

import ast
import functools
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = ROOT / "mavformation"
SIM = ROOT / "sim"

PURE_CORE = (
    "arrays",
    "geometry", "world", "clearance", "random_maps", "planning", "formation",
    "tape", "state", "errors", "frames", "config",
)
IO_MODULES = {
    "pymavlink", "mavsdk", "rerun", "asyncio", "socket", "selectors", "time", "random", "os", "io",
    "pathlib", "subprocess", "threading", "tomllib", "json", "logging.handlers", "urllib", "http",
}


@functools.cache  # each file is parsed and walked once for all the rules below
def _import_nodes(path: Path) -> tuple[ast.Import | ast.ImportFrom, ...]:
    tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    return tuple(n for n in ast.walk(tree) if isinstance(n, ast.Import | ast.ImportFrom))


@functools.cache
def _imports(path: Path) -> set[str]:
    found: set[str] = set()
    for node in _import_nodes(path):
        if isinstance(node, ast.Import):
            found.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            found.add(node.module)
        elif isinstance(node, ast.ImportFrom) and node.level > 0:
            # relative imports stay inside their own package: resolve them to absolute names
            base = path.relative_to(ROOT).with_suffix("").parts[: -node.level]
            found.add(".".join([*base, node.module] if node.module else base))
    return found


def _modules(root: Path) -> list[Path]:
    return sorted(p for p in root.rglob("*.py") if "__pycache__" not in p.parts)


def _core_files() -> list[Path]:
    files: list[Path] = []
    for name in PURE_CORE:
        target = PACKAGE / name
        files.extend(_modules(target) if target.is_dir() else [target.with_suffix(".py")])
    return [f for f in files if f.exists()]


def _top(name: str) -> str:
    return name.split(".", maxsplit=1)[0]


@pytest.mark.parametrize("path", _core_files(), ids=lambda p: str(p.relative_to(ROOT)))
def test_pure_core_imports_no_io(path: Path) -> None:
    bad = {m for m in _imports(path) if m in IO_MODULES or _top(m) in IO_MODULES}
    assert not bad, f"{path.relative_to(ROOT)} imports I/O modules {sorted(bad)}"


@pytest.mark.parametrize("path", _core_files(), ids=lambda p: str(p.relative_to(ROOT)))
def test_pure_core_stays_below_the_io_layers(path: Path) -> None:
    upper = ("mavformation.bridge", "mavformation.telemetry", "mavformation.runtime", "mavformation.cli",
             "mavformation.commands", "mavformation.bench", "mavformation.mission", "mavformation_sim")
    bad = {m for m in _imports(path) if m.startswith(upper)}
    assert not bad, f"{path.relative_to(ROOT)} imports upper layers {sorted(bad)}"


def test_planning_and_formation_do_not_import_each_other() -> None:
    for own, other in (("planning", "formation"), ("formation", "planning")):
        for path in _modules(PACKAGE / own):
            bad = {m for m in _imports(path) if m.startswith(f"mavformation.{other}")}
            assert not bad, f"{path.relative_to(ROOT)} imports {sorted(bad)}"


def test_only_the_bridge_imports_pymavlink_on_the_ground_side() -> None:
    for path in _modules(PACKAGE):
        if (PACKAGE / "bridge") in path.parents:
            continue
        bad = {m for m in _imports(path) if _top(m) == "pymavlink"}
        assert not bad, f"{path.relative_to(ROOT)} imports pymavlink; only mavformation/bridge may"


def test_sim_and_ground_side_share_no_code() -> None:
    for path in _modules(SIM):
        bad = {m for m in _imports(path) if _top(m) == "mavformation"}
        assert not bad, f"{path.relative_to(ROOT)} imports the ground side {sorted(bad)}"
    for path in _modules(PACKAGE):
        bad = {m for m in _imports(path) if _top(m) == "mavformation_sim"}
        assert not bad, f"{path.relative_to(ROOT)} imports the simulator {sorted(bad)}; start it as a process"


def _module_name(path: Path) -> str:
    parts = path.relative_to(ROOT).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _internal_edges(path: Path, known: set[str]) -> set[str]:
    """Modules of `known` that `path` imports anywhere (TYPE_CHECKING and function-level imports too);
    `from pkg import name` counts as an import of `pkg.name` when that is a module."""
    own = _module_name(path).split(".")
    package = own if path.name == "__init__.py" else own[:-1]
    found: set[str] = set()
    for node in _import_nodes(path):
        if isinstance(node, ast.Import):
            found.update(alias.name for alias in node.names)
        else:
            base = node.module or ""
            if node.level:
                anchor = package[: len(package) - (node.level - 1)]
                base = ".".join([*anchor, node.module] if node.module else anchor)
            for alias in node.names:
                found.add(f"{base}.{alias.name}" if f"{base}.{alias.name}" in known else base)
    return {name for name in found if name in known}


def _cycle(graph: dict[str, set[str]]) -> list[str] | None:
    """One import cycle of `graph` (as a path that returns to its start), or None."""
    state: dict[str, int] = {}  # 1 = on the current path, 2 = finished
    path: list[str] = []

    def visit(node: str) -> list[str] | None:
        state[node] = 1
        path.append(node)
        for nxt in sorted(graph[node]):
            if state.get(nxt) == 1:
                return [*path[path.index(nxt):], nxt]
            if nxt not in state and (found := visit(nxt)) is not None:
                return found
        path.pop()
        state[node] = 2
        return None

    for start in sorted(graph):
        if start not in state and (found := visit(start)) is not None:
            return found
    return None


@pytest.mark.parametrize("root", [PACKAGE, SIM], ids=lambda p: p.name)
def test_imports_have_no_cycles(root: Path) -> None:
    files = {_module_name(path): path for path in _modules(root)}
    known = set(files)
    graph = {name: _internal_edges(path, known) - {name} for name, path in files.items()}
    cycle = _cycle(graph)
    assert cycle is None, "import cycle: " + " -> ".join(cycle or [])
