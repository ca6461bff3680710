"""A copy of the repository alone (its tracked files, no sibling folders) collects every test,
and the tests that compare against the official ODrive DBC run there without a skip.

This is what a user's clone looks like: nothing above the repository exists. The tests once read
``../shared/reference/``, which only the CI machine had; in a clone 32 of them were skipped and
one failed (issue 19).
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parent.parent


def _tracked_files() -> list[str]:
    """Files git tracks, plus new ones not ignored (what the next commit would hold)."""
    if shutil.which("git") is None or not (REPO / ".git").exists():
        pytest.skip("needs a git checkout (git ls-files names the repository's files)")
    out = subprocess.run(
        ["git", "ls-files", "-z", "--cached", "--others", "--exclude-standard"],
        cwd=REPO, capture_output=True, check=True, timeout=60,
    ).stdout.decode()
    return [name for name in out.split("\0") if name and (REPO / name).is_file()]


@pytest.fixture(scope="module")
def clone(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The tracked files copied into an empty folder, in a parent with nothing else in it."""
    root = tmp_path_factory.mktemp("fresh") / "etwrv"
    for name in _tracked_files():
        target = root / name
        target.parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(REPO / name, target)
    return root


def _pytest(clone: Path, *args: str) -> subprocess.CompletedProcess[str]:
    # The copy's own packages first (the venv's editable install points at this checkout).
    env = {**os.environ, "PYTHONPATH": str(clone), "PYTHONDONTWRITEBYTECODE": "1"}
    return subprocess.run(
        [sys.executable, "-m", "pytest", "-p", "no:cacheprovider", *args],
        cwd=clone, env=env, capture_output=True, text=True, timeout=600,
    )


def test_the_copy_collects_every_test(clone: Path) -> None:
    here = _pytest(REPO, "--collect-only", "-q")
    there = _pytest(clone, "--collect-only", "-q")
    assert there.returncode == 0, there.stdout[-3000:] + there.stderr[-2000:]
    assert "SKIPPED" not in there.stdout
    # "576 tests collected in 6.5s"; with an error it reads "575 tests collected, 1 error in".
    count = re.search(r"(\d+) tests? collected", there.stdout)
    assert count is not None and f"{count.group(0)} in " in there.stdout, there.stdout[-2000:]
    assert count.group(0) in here.stdout, (count.group(0), here.stdout[-300:])


def test_official_dbc_tests_run_in_the_copy(clone: Path) -> None:
    proc = _pytest(clone, "-q", "-rs", "tests/test_dbc.py", "tests/test_odrive_emulator.py")
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-2000:]
    assert "skipped" not in proc.stdout.lower(), proc.stdout[-3000:]


def test_no_test_reads_above_the_repository() -> None:
    """A path climbing out of the repository (../shared, parents[2] of a test file) is a defect."""
    climbing = re.compile(r"\.\./shared|\"shared\"\s*/\s*\"reference\"|parents\[[2-9]\]")
    offenders = [
        path.name for path in (REPO / "tests").glob("*.py")
        if path.name != Path(__file__).name and climbing.search(path.read_text(encoding="utf-8"))
    ]
    assert offenders == []
