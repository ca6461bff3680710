"""Packaging metadata a user can trust: the SPDX licence with its file, PEP 561 markers in every
package, and the minimum-versions constraints pinning exactly the declared lower bounds
(the CI's minimum-versions job installs those: tools/min-versions-test)."""

from __future__ import annotations

import re
import tomllib
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
PYPROJECT = tomllib.loads((REPO / "pyproject.toml").read_text(encoding="utf-8"))
CONSTRAINTS = REPO / "tools" / "constraints-min.txt"
# Pinned in the constraints although pyproject does not name them: what an extra brings in.
IMPLIED = {"msgpack": "1.1.0"}  # python-can[multicast] 4.6.0: msgpack~=1.1.0


def _norm(name: str) -> str:
    return re.sub(r"[-_.]+", "-", name).lower()


def _lower_bounds() -> dict[str, str]:
    project = PYPROJECT["project"]
    reqs = list(project["dependencies"])
    for extra in project["optional-dependencies"].values():
        reqs += [r for r in extra if not r.startswith("etwrv")]
    bounds = {}
    for req in reqs:
        m = re.fullmatch(r"([A-Za-z0-9_.-]+)(\[[^\]]+\])?>=([0-9.]+)", req.replace(" ", ""))
        assert m, f"{req!r}: every dependency needs a plain >= lower bound"
        bounds[_norm(m.group(1))] = m.group(3)
    return bounds


def _pins() -> dict[str, str]:
    pins = {}
    for line in CONSTRAINTS.read_text(encoding="utf-8").splitlines():
        line = line.split("#", 1)[0].strip()
        if line:
            name, version = line.split("==")
            pins[_norm(name)] = version
    return pins


def test_constraints_pin_every_lower_bound_exactly() -> None:
    bounds = _lower_bounds()
    pins = _pins()
    assert bounds["python-can"] == "4.6.0"  # can.cli first appears in 4.6.0
    for name, bound in bounds.items():
        assert name in pins, f"{name} has no pin in {CONSTRAINTS.name}"
        assert tuple(int(x) for x in pins[name].split(".")) == tuple(
            int(x) for x in (bound.split(".") + ["0"] * 3)[: len(pins[name].split("."))]), name
    assert set(pins) - set(bounds) == set(IMPLIED)
    assert all(pins[k] == v for k, v in IMPLIED.items())


def test_build_system_pins_the_lower_bound_too() -> None:
    setuptools = [r for r in PYPROJECT["build-system"]["requires"] if r.startswith("setuptools")]
    assert setuptools == ["setuptools>=77.0.1"]  # the SPDX licence expression (77.0.0: yanked)
    assert _lower_bounds()["setuptools"] == "77.0.1"


def test_spdx_licence_and_its_file() -> None:
    project = PYPROJECT["project"]
    assert project["license"] == "MIT" and project["license-files"] == ["LICENSE"]
    text = (REPO / "LICENSE").read_text(encoding="utf-8")
    assert text.startswith("MIT License") and "the etwrv authors" in text
    assert "Typing :: Typed" in project["classifiers"]


def test_every_package_is_typed() -> None:
    data = PYPROJECT["tool"]["setuptools"]["package-data"]
    for package in PYPROJECT["tool"]["setuptools"]["packages"]:
        if package == "etwrv_can.data":  # the DBC data package (dbc/), no Python modules
            continue
        assert (REPO / package.replace(".", "/") / "py.typed").is_file(), package
        assert "py.typed" in data.get(package, []), package
