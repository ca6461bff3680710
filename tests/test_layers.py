"""The package direction, checked on every import in the source (docs/conventions.md):

    etwrv  ──►  firmware_py, plant_emulator  ──►  etwrv_can

``firmware_py`` and ``plant_emulator`` never import each other (the controller must not know
whether it talks to the emulator or to real drives), neither imports ``etwrv``, and the codec
package imports none of the three. Imports inside functions count too: a lazy import is still a
dependency.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent

# package -> the project packages it must not import
FORBIDDEN: dict[str, frozenset[str]] = {
    "etwrv_can": frozenset({"firmware_py", "plant_emulator", "etwrv"}),
    "firmware_py": frozenset({"plant_emulator", "etwrv"}),
    "plant_emulator": frozenset({"firmware_py", "etwrv"}),
    "etwrv": frozenset(),
}


def imported_packages(path: Path) -> list[tuple[int, str]]:
    """(line, top-level package) of every absolute import in the file, nested ones included."""
    tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    found: list[tuple[int, str]] = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found.extend((node.lineno, alias.name.split(".")[0]) for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            found.append((node.lineno, node.module.split(".")[0]))
    return found


def violations(package: str) -> list[str]:
    """Every import in ``package`` against its FORBIDDEN set, as 'file:line imports pkg'."""
    bad: list[str] = []
    for path in sorted((ROOT / package).rglob("*.py")):
        for line, top in imported_packages(path):
            if top in FORBIDDEN[package]:
                bad.append(f"{path.relative_to(ROOT)}:{line} imports {top}")
    return bad


@pytest.mark.parametrize("package", sorted(FORBIDDEN))
def test_package_direction(package: str) -> None:
    assert (ROOT / package / "__init__.py").is_file(), f"{package} is not a package"
    assert violations(package) == []


def test_the_checker_sees_a_violation(tmp_path: Path) -> None:
    """The scan finds nested and from-imports (so a clean result above means something)."""
    src = tmp_path / "mod.py"
    src.write_text(
        "import os\n"
        "def f():\n"
        "    from plant_emulator.drive import DriveParams\n"
        "    import etwrv.cli as cli\n"
        "from . import sibling\n",
        encoding="utf-8",
    )
    assert imported_packages(src) == [(1, "os"), (3, "plant_emulator"), (4, "etwrv")]


def test_every_source_package_is_covered() -> None:
    """A new top-level package must be given its place in the direction above."""
    packages = {
        p.parent.name for p in ROOT.glob("*/__init__.py")
        if p.parent.name not in {"tests", "tools", "dbc"}
    }
    assert packages == set(FORBIDDEN)
