"""The optional mypyc build (setup.py NATIVE_MODULES, tools/build-native) computes exactly what the
pure-Python source computes.

The compiled modules are generated from the same source, with C doubles and the same libm, so
every closed loop must give the same trace bit for bit: a mypyc semantics difference (a float
boxed as an int, a changed operation order, a type coercion) shows up here as a differing byte
in trace.csv. The build takes about a minute; ETWRV_NATIVE_DIR names one that exists already
(the CI's native tier builds it once and runs the whole suite against it as well).
"""

from __future__ import annotations

import ast
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parent.parent

pytestmark = pytest.mark.slow


def _native_modules_declared() -> list[str]:
    """setup.py's NATIVE_MODULES as dotted names (read, not executed: it calls setup())."""
    tree = ast.parse((REPO / "setup.py").read_text())
    for node in tree.body:
        if isinstance(node, ast.Assign) and any(
            isinstance(t, ast.Name) and t.id == "NATIVE_MODULES" for t in node.targets
        ):
            paths = ast.literal_eval(node.value)
            return [p.removesuffix(".py").replace("/", ".") for p in paths]
    raise AssertionError("setup.py has no NATIVE_MODULES")


def _env(native: Path | None) -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    env["MPLBACKEND"] = "Agg"
    if native is not None:
        env["PYTHONPATH"] = str(native)
    return env


@pytest.fixture(scope="module")
def native_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    given = os.environ.get("ETWRV_NATIVE_DIR")
    if given:
        return Path(given)
    out = tmp_path_factory.mktemp("native")
    proc = subprocess.run([str(REPO / "tools" / "build-native"), str(out)],
                          capture_output=True, text=True, timeout=900,
                          env={**_env(None), "PYTHON": sys.executable})
    if proc.returncode == 77:
        pytest.skip(proc.stdout.strip() or "build-native cannot run here")
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-2000:]
    return out


def _loaders(native: Path | None, cwd: Path) -> dict[str, str]:
    code = (
        "import importlib, json, sys\n"
        f"names = {_native_modules_declared()!r}\n"
        "print(json.dumps({n: importlib.import_module(n).__file__ for n in names}))\n"
    )
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          cwd=cwd, env=_env(native), timeout=120, check=True)
    files: dict[str, str] = json.loads(proc.stdout)
    return files


def test_every_declared_module_is_compiled(native_dir: Path, tmp_path: Path) -> None:
    for name, file in _loaders(native_dir, tmp_path).items():
        assert file.startswith(str(native_dir)), (name, file)
        assert file.endswith(".so"), f"{name} is not compiled: {file}"


def test_pure_run_uses_the_source(tmp_path: Path) -> None:
    """The comparison below is only meaningful if the other side really is the source."""
    for name, file in _loaders(None, tmp_path).items():
        assert file.endswith(".py"), f"{name} comes from {file}: a stale build shadows the source"


def _run(native: Path | None, scenario: str, controller: str, out: Path) -> dict[str, object]:
    proc = subprocess.run(
        [sys.executable, "-m", "etwrv", "run", scenario, "--mode", "inprocess",
         "--controller", controller, "--out", str(out), "--json"],
        capture_output=True, text=True, cwd=out.parent, env=_env(native), timeout=600,
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    metrics: dict[str, object] = json.loads(proc.stdout.strip().splitlines()[-1])
    return metrics


@pytest.mark.parametrize(("scenario", "controller"),
                         [("fig4", "fwnn"), ("fig4", "fbfn"), ("fig4", "lqr"), ("fig3", "fwnn")])
def test_closed_loop_is_bit_identical(native_dir: Path, tmp_path: Path, scenario: str,
                                      controller: str) -> None:
    """Plant, sensor and drive models and the control step, compiled against pure: the same
    trace.csv byte for byte (every value is written with repr, all 17 digits)."""
    pure = _run(None, scenario, controller, tmp_path / "pure")
    compiled = _run(native_dir, scenario, controller, tmp_path / "native")
    assert compiled == pure
    a = (tmp_path / "pure" / "trace.csv").read_bytes()
    b = (tmp_path / "native" / "trace.csv").read_bytes()
    assert len(a.splitlines()) > 2000
    if a != b:
        for k, (la, lb) in enumerate(zip(a.splitlines(), b.splitlines(), strict=False)):
            assert la == lb, f"first difference at trace row {k}:\n{la!r}\n{lb!r}"
        raise AssertionError("the traces differ in length")
