"""The wheel ships every package: pyproject lists packages by name, so a new folder left out of the list
works in the editable checkout and is missing from a real install."""

from __future__ import annotations

import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_every_package_folder_is_listed_in_pyproject() -> None:
    setuptools = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]
    listed = set(setuptools["packages"])
    for name, folder in setuptools["package-dir"].items():
        found = {".".join((name, *init.parent.relative_to(ROOT / folder).parts))
                 for init in (ROOT / folder).rglob("__init__.py")}
        assert found <= listed, f"not in [tool.setuptools] packages: {sorted(found - listed)}"
        assert name in found
