"""The built wheel works on its own, outside the checkout.

The wheel is built from a copy of exactly what pyproject.toml declares (so a file the wheel
needs but pyproject forgets shows up here, not on a user's machine), installed into a fresh venv
in tmp_path, and run from a directory outside the checkout. The venv sees the system
site-packages only for the third-party dependencies (numpy, python-can, ...); the project itself
must come from the wheel, which every test checks through ``__file__``.
"""

from __future__ import annotations

import configparser
import json
import os
import shutil
import site
import subprocess
import sys
import tomllib
import zipfile
from collections.abc import Iterator
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parent.parent
CONSOLE_SCRIPTS = ("etwrv", "etwrv-controller", "etwrv-emulator")
PROJECT_PACKAGES = ("etwrv", "etwrv_can", "firmware_py", "plant_emulator")

pytestmark = pytest.mark.slow


def _pyproject() -> dict:
    with (REPO / "pyproject.toml").open("rb") as f:
        return tomllib.load(f)


def _source_roots(config: dict) -> set[str]:
    """Top-level paths of the checkout that the build reads (packages and package-dir)."""
    setuptools_cfg = config["tool"]["setuptools"]
    package_dir: dict[str, str] = setuptools_cfg.get("package-dir", {})
    roots = {name.split(".")[0] for name in setuptools_cfg["packages"]}
    roots |= {path.split("/")[0] for path in package_dir.values()}
    return roots


def _clean_env() -> dict[str, str]:
    """The environment without anything that would point Python back at the checkout."""
    env = {k: v for k, v in os.environ.items() if not k.startswith(("PYTHON", "VIRTUAL_ENV"))}
    env["PYTHONDONTWRITEBYTECODE"] = "1"
    env["MPLBACKEND"] = "Agg"
    return env


@pytest.fixture(scope="module")
def built_wheel(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Build the wheel (no network: no build isolation) from a copy of the declared sources."""
    config = _pyproject()
    src = tmp_path_factory.mktemp("src")
    for name in ("pyproject.toml", "setup.py", "README.md", "LICENSE"):
        shutil.copy2(REPO / name, src / name)
    for root in sorted(_source_roots(config)):
        shutil.copytree(REPO / root, src / root,
                        ignore=shutil.ignore_patterns("__pycache__", "*.pyc"))
    dist = tmp_path_factory.mktemp("dist")
    result = subprocess.run(
        [sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation",
         "--no-index", "-q", "-w", str(dist), str(src)],
        capture_output=True, text=True, env=_clean_env(), timeout=300,
    )
    assert result.returncode == 0, result.stdout + result.stderr
    wheels = list(dist.glob("etwrv-*.whl"))
    assert len(wheels) == 1, wheels
    return wheels[0]


@pytest.fixture(scope="module")
def venv_bin(built_wheel: Path, tmp_path_factory: pytest.TempPathFactory) -> Iterator[Path]:
    """A fresh venv (system site-packages for the dependencies) with only the wheel installed."""
    venv = tmp_path_factory.mktemp("venv")
    subprocess.run([sys.executable, "-m", "venv", "--system-site-packages", "--without-pip",
                    str(venv)], check=True, timeout=120)
    python = venv / "bin" / "python"
    _see_our_dependencies(python)
    # The system pip, run by the venv's interpreter, installs into the venv.
    result = subprocess.run(
        [str(python), "-m", "pip", "install", "--no-deps", "--no-index", "--force-reinstall",
         "-q", str(built_wheel)],
        capture_output=True, text=True, env=_clean_env(), timeout=300,
    )
    assert result.returncode == 0, result.stdout + result.stderr
    yield venv / "bin"


def _see_our_dependencies(python: Path) -> None:
    """When the tests themselves run in a venv (as .ci/run does), --system-site-packages sees
    only the base interpreter's packages, not that venv's numpy, python-can, cantools, ...:
    append that venv's site-packages to the fresh venv's path with a .pth file. A plain path
    entry (not a site dir) does not run the .pth files in it, so the checkout's editable
    install there stays invisible and the project can only come from the wheel."""
    if sys.prefix == sys.base_prefix:
        return
    ours = [p for p in site.getsitepackages() if Path(p).is_relative_to(sys.prefix)]
    purelib = subprocess.run(
        [str(python), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
        capture_output=True, text=True, check=True, env=_clean_env(), timeout=60,
    ).stdout.strip()
    (Path(purelib) / "_etwrv_test_dependencies.pth").write_text("\n".join(ours) + "\n")


def _run(argv: list[str], cwd: Path, timeout_s: float = 300) -> subprocess.CompletedProcess[str]:
    return subprocess.run(argv, cwd=cwd, capture_output=True, text=True, env=_clean_env(),
                          timeout=timeout_s)


def test_wheel_holds_the_dbc_scenarios_and_console_scripts(built_wheel: Path) -> None:
    with zipfile.ZipFile(built_wheel) as whl:
        names = set(whl.namelist())
        entry_points = configparser.ConfigParser()
        entry_points.read_string(next(whl.read(n).decode() for n in names
                                      if n.endswith(".dist-info/entry_points.txt")))
    dbc_entries = [n for n in names if n.endswith("/etwrv.dbc")]
    assert dbc_entries, "etwrv.dbc is not in the wheel"
    assert all(n.startswith("etwrv_can/data/") for n in dbc_entries), dbc_entries
    shipped = sorted(p.name for p in (REPO / "plant_emulator" / "scenarios").glob("*.toml"))
    assert {"fig3.toml", "fig4.toml"} <= set(shipped)
    for name in shipped:
        assert f"plant_emulator/scenarios/{name}" in names, f"scenario {name} is not in the wheel"
    for package in PROJECT_PACKAGES:
        for init in sorted((REPO / package).rglob("__init__.py")):
            relative = init.relative_to(REPO).as_posix()
            assert relative in names, f"package {init.parent.relative_to(REPO)} is not in the wheel"
            typed = (init.parent / "py.typed").relative_to(REPO).as_posix()
            assert typed in names, f"{typed} is not in the wheel (PEP 561)"
    assert any(n.endswith(".dist-info/licenses/LICENSE") for n in names), "no LICENSE in the wheel"
    scripts = dict(entry_points["console_scripts"]) if "console_scripts" in entry_points else {}
    assert set(CONSOLE_SCRIPTS) <= set(scripts), f"console scripts in the wheel: {scripts}"


def test_installed_wheel_is_used_and_finds_its_data(venv_bin: Path, tmp_path: Path) -> None:
    venv_root = venv_bin.parent.resolve()
    probe = (
        "import importlib.resources, json, etwrv, etwrv_can, firmware_py, plant_emulator\n"
        "from etwrv_can.dbc import dbc_path, load_database\n"
        "from plant_emulator.scenario import load_scenario, shipped_scenarios\n"
        "db = load_database()\n"
        "print(json.dumps({'files': [m.__file__ for m in (etwrv, etwrv_can, firmware_py,"
        " plant_emulator)], 'dbc': str(dbc_path()), 'messages': len(db.messages),"
        " 'scenarios': list(shipped_scenarios()), 'fig4': load_scenario('fig4').name,"
        " 'scenario_dir': str(importlib.resources.files('plant_emulator.scenarios'))}))\n"
    )
    result = _run([str(venv_bin / "python"), "-c", probe], cwd=tmp_path)
    assert result.returncode == 0, result.stderr
    found = json.loads(result.stdout)
    for path in [*found["files"], found["dbc"], found["scenario_dir"]]:
        assert Path(path).resolve().is_relative_to(venv_root), f"{path} is not from the wheel"
        assert not Path(path).resolve().is_relative_to(REPO), f"{path} is from the checkout"
    assert found["messages"] > 0
    assert {"fig3", "fig4"} <= set(found["scenarios"])
    assert found["fig4"] == "fig4"


def test_console_scripts_start(venv_bin: Path, tmp_path: Path) -> None:
    for script in CONSOLE_SCRIPTS:
        result = _run([str(venv_bin / script), "--help"], cwd=tmp_path, timeout_s=120)
        assert result.returncode == 0, f"{script} --help: {result.stderr}"
        assert "usage:" in result.stdout


def test_fig4_inprocess_runs_from_the_wheel(venv_bin: Path, tmp_path: Path) -> None:
    out = tmp_path / "run"
    result = _run([str(venv_bin / "etwrv"), "run", "fig4", "--mode", "inprocess", "--json",
                   "--out", str(out)], cwd=tmp_path)
    assert result.returncode == 0, result.stdout + result.stderr
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["scenario"] == "fig4"
    assert metrics["mode"] == "inprocess"
    assert metrics["balanced"] is True
    assert metrics["cycles"] > 0
    assert metrics["max_abs_pitch_deg"] < 30.0
