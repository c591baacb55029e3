"""The layer rules of DESIGN.md §2, enforced over the source's import statements."""

from __future__ import annotations

import ast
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


def _imports(path: Path) -> set[str]:
    tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    found: set[str] = set()
    for node in ast.walk(tree):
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
