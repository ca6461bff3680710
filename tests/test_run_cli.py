"""`etwrv run` as a user meets it: one test per row of the exit-code table (docs/processes.md),
run folders that are atomic and contained, one-line errors, a closed pipe, the summary.

Scenarios are short copies of the shipped fig4 (1 s) written to tmp_path, so each run is quick;
the two-process runs use the lockstep mode on a udp_multicast bus of their own.
"""

from __future__ import annotations

import json
import os
import random
import re
import shlex
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import pytest

from etwrv.analysis.metrics import EXIT_BAD_ARGUMENTS, EXIT_FELL_OR_FAULT, EXIT_INTERRUPTED, EXIT_OK
from etwrv.cli import main
from etwrv.runners.busconfig import TwoProcessError, bus_arguments, configured_bus
from plant_emulator.scenario import load_scenario

FIG4 = Path(__file__).resolve().parent.parent / "plant_emulator" / "scenarios" / "fig4.toml"


def _scenario(tmp_path: Path, name: str, duration_s: float = 1.0, f2: float = 0.0) -> Path:
    """fig4 shortened (and with a pitch disturbance f2 to make it fall), as a TOML file."""
    text = FIG4.read_text(encoding="utf-8")
    text = text.replace('name = "fig4"', f'name = "{name}"')
    text = text.replace("duration_s = 5.0", f"duration_s = {duration_s}")
    text = text.replace("f2 = 0.0", f"f2 = {f2}")
    path = tmp_path / f"{name}.toml"
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(text, encoding="utf-8")
    load_scenario(path)  # still a valid scenario
    return path


def _etwrv(*args: str, cwd: Path, env: dict[str, str] | None = None,
           timeout: float = 300.0) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "etwrv", *args], cwd=cwd, capture_output=True,
                          text=True, timeout=timeout, env={**os.environ, **(env or {})})


def _bus_env() -> dict[str, str]:
    """A udp_multicast bus of the test's own, given as python-can's environment."""
    rng = random.Random()
    group = f"239.{rng.randint(1, 254)}.{rng.randint(1, 254)}.{rng.randint(1, 254)}"
    return {"CAN_INTERFACE": "udp_multicast", "CAN_CHANNEL": group,
            "CAN_CONFIG": json.dumps({"port": rng.randint(20000, 60000)})}


def _one_line_error(stderr: str) -> None:
    assert "Traceback" not in stderr, stderr
    lines = [line for line in stderr.splitlines() if "error" in line]
    assert len(lines) == 1, stderr


# ---------------------------------------------------------------- exit code rows
def test_exit_0_balanced_with_a_short_summary(tmp_path: Path) -> None:
    toml = _scenario(tmp_path, "short")
    proc = _etwrv("run", str(toml), "--mode", "inprocess", "--out", "out", cwd=tmp_path)
    assert proc.returncode == EXIT_OK, proc.stderr
    lines = proc.stdout.splitlines()
    assert lines[0].startswith("short · fwnn · inprocess · float backend: balanced")
    assert "max |pitch|" in lines[1] and "speed RMS error" in lines[1]
    assert lines[-1].startswith("wrote out/: ") and "metrics.json" in lines[-1]
    assert len(lines) <= 5 and "{" not in proc.stdout  # no dict dumps: metrics.json has them
    metrics = json.loads((tmp_path / "out" / "metrics.json").read_text())
    assert metrics["balanced"] is True and metrics["interrupted"] is False


def test_exit_3_when_it_falls(tmp_path: Path) -> None:
    toml = _scenario(tmp_path, "fall", f2=50.0)
    proc = _etwrv("run", str(toml), "--mode", "inprocess", "--out", "out", "--json",
                  cwd=tmp_path)
    assert proc.returncode == EXIT_FELL_OR_FAULT, proc.stderr
    metrics = json.loads(proc.stdout.splitlines()[-1])  # --json: the last line
    assert metrics["balanced"] is False and "fall" in metrics["faults"]
    assert "FAILED" in proc.stderr and "not balanced" in proc.stderr


@pytest.mark.parametrize(("argv", "says"), [
    (["--out", ""], "--out must name a folder"),
    (["--out", "."], "current folder"),
    (["--bus-log", "../x.log"], "inside the run folder"),
    (["--bus-log", "/tmp/x.log"], "inside the run folder"),
    (["--bus-log", "metrics.json"], "one of the run's own files"),
    (["--mode", "inprocess", "--bus-log", "bus.asc"], "--bus-log applies to the two-process"),
    (["--mode", "inprocess", "--force"], "--force applies to the two-process"),
    (["--mode", "nosuch"], "invalid choice"),
])
def test_exit_2_bad_arguments_one_line(tmp_path: Path, capsys: pytest.CaptureFixture[str],
                                       monkeypatch: pytest.MonkeyPatch, argv: list[str],
                                       says: str) -> None:
    toml = _scenario(tmp_path, "short")
    monkeypatch.chdir(tmp_path)
    assert main(["run", str(toml), *argv]) == EXIT_BAD_ARGUMENTS
    err = capsys.readouterr().err
    assert says in err
    _one_line_error(err)
    assert not (tmp_path / "runs").exists() and not (tmp_path / "x.log").exists()


def test_exit_2_for_a_folder_that_holds_no_run(tmp_path: Path,
                                               capsys: pytest.CaptureFixture[str]) -> None:
    (tmp_path / "mine").mkdir()
    (tmp_path / "mine" / "thesis.tex").write_text("precious")
    assert main(["run", "fig4", "--mode", "inprocess", "--out", str(tmp_path / "mine")]) == 2
    assert "holds no earlier run" in capsys.readouterr().err
    assert (tmp_path / "mine" / "thesis.tex").read_text() == "precious"


def test_exit_2_virtual_bus_fails_fast_and_leaves_nothing(tmp_path: Path) -> None:
    toml = _scenario(tmp_path, "short")
    proc = _etwrv("run", str(toml), "--out", "out", cwd=tmp_path,
                  env={"CAN_INTERFACE": "virtual"}, timeout=60.0)
    assert proc.returncode == EXIT_BAD_ARGUMENTS
    assert "cannot join the controller and the emulator" in proc.stderr
    assert "--mode inprocess" in proc.stderr
    _one_line_error(proc.stderr)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["short.toml"]


def test_exit_2_bus_that_does_not_open_leaves_no_commands(tmp_path: Path) -> None:
    """No AF_CAN here (EAFNOSUPPORT), no such interface on a SocketCAN host (ENODEV)."""
    toml = _scenario(tmp_path, "short")
    proc = _etwrv("run", str(toml), "--out", "out", cwd=tmp_path, timeout=60.0,
                  env={"CAN_INTERFACE": "socketcan", "CAN_CHANNEL": "nosuchcan9"})
    assert proc.returncode == EXIT_BAD_ARGUMENTS
    assert "cannot open the CAN bus socketcan nosuchcan9" in proc.stderr
    _one_line_error(proc.stderr)
    assert not list(tmp_path.rglob("commands.txt")) and not (tmp_path / "out").exists()
    assert not list(tmp_path.glob(".out.partial-*"))


def test_socketcan_without_kernel_support_names_the_fix() -> None:
    import socket

    from etwrv_can.cliargs import bus_error

    try:
        socket.socket(socket.AF_CAN, socket.SOCK_RAW, socket.CAN_RAW).close()
    except OSError as exc:
        message = bus_error(exc, "socketcan", "vcan0")
    else:
        pytest.skip("this kernel has AF_CAN; the message is for kernels without it")
    assert "the kernel has no SocketCAN (AF_CAN); use udp_multicast" in message
    assert "load vcan" in message


def test_exit_1_when_a_process_fails(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                     capsys: pytest.CaptureFixture[str]) -> None:
    """A process that fails mid-run (here: the runner says so): 1, the logs kept in place."""
    import etwrv.runners.twoprocess as twoprocess

    def failing(*_args: object, out_dir: Path, **_kw: object) -> dict[str, Any]:
        (out_dir / "controller.log").write_text("controller ERROR something\n")
        raise TwoProcessError("the controller exited (1) before the emulator "
                              f"finished (logs in {out_dir})")

    monkeypatch.setattr(twoprocess, "run_two_process", failing)
    monkeypatch.chdir(tmp_path)
    assert main(["run", "fig4", "--out", "out", "--quiet"]) == 1
    err = capsys.readouterr().err
    assert "the controller exited (1)" in err and "(logs in out)" in err  # where they are now
    _one_line_error(err)
    assert (tmp_path / "out" / "controller.log").is_file()


def _wait_for(path: Path, pattern: str, proc: subprocess.Popen[str], limit_s: float) -> None:
    end = time.monotonic() + limit_s  # a liveness bound, not a timing claim
    while time.monotonic() < end and proc.poll() is None:
        if path.exists() and re.search(pattern, path.read_text(errors="replace")):
            return
        time.sleep(0.1)
    raise AssertionError(f"never saw {pattern!r} in {path}")


@pytest.mark.slow
def test_exit_130_on_sigint_to_the_group_with_interrupted_metrics(tmp_path: Path) -> None:
    """SIGINT to the whole process group, outside a terminal: 130, metrics.json of what was
    complete marked interrupted, the folder renamed into place."""
    toml = _scenario(tmp_path, "long", duration_s=30.0)
    err = tmp_path / "stderr.txt"
    with err.open("w") as fh:
        proc = subprocess.Popen(
            [sys.executable, "-m", "etwrv", "run", str(toml), "--out", "out"], cwd=tmp_path,
            stdout=subprocess.PIPE, stderr=fh, text=True, start_new_session=True,
            env={**os.environ, **_bus_env()},
        )
        try:
            # Progress lines reach a redirected stderr: wait until 1 s has been simulated.
            _wait_for(err, r"\b[1-9]\d*\.\d\d s simulated", proc, 120.0)
            os.killpg(proc.pid, signal.SIGINT)
            stdout, _ = proc.communicate(timeout=60.0)
        finally:
            if proc.poll() is None:
                os.killpg(proc.pid, signal.SIGKILL)
                proc.wait()
    assert proc.returncode == EXIT_INTERRUPTED, err.read_text()
    metrics = json.loads((tmp_path / "out" / "metrics.json").read_text())
    assert metrics["interrupted"] is True and metrics["balanced"] is False
    assert metrics["cycles"] > 0  # what was complete: the samples up to the signal
    assert "Traceback" not in err.read_text()
    assert "INTERRUPTED" in stdout
    assert not list(tmp_path.glob(".out.partial-*"))


# ---------------------------------------------------------------- a two-process run
@pytest.fixture(scope="module")
def lockstep_run(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    """One short lockstep run, its bus given by python-can's environment (the port in
    CAN_CONFIG), stdout and stderr redirected to files."""
    tmp = tmp_path_factory.mktemp("lockstep")
    toml = _scenario(tmp, "short")
    env = _bus_env()
    proc = _etwrv("run", str(toml), "--out", "out", "--bus-log", "bus.asc", cwd=tmp, env=env)
    return {"proc": proc, "out": tmp / "out", "env": env, "tmp": tmp, "toml": toml}


@pytest.mark.slow
def test_lockstep_run_exit_0_progress_and_summary(lockstep_run: dict[str, Any]) -> None:
    proc = lockstep_run["proc"]
    assert proc.returncode == EXIT_OK, proc.stdout + proc.stderr
    assert "s simulated" in proc.stderr  # progress although stderr is not a terminal
    assert "bus load" in proc.stdout and "wrote out/:" in proc.stdout
    assert "{" not in proc.stdout
    # An orderly end of run is not a warning (the controller logs at WARNING without -v).
    assert "SAFE at cycle" not in (lockstep_run["out"] / "controller.log").read_text()


@pytest.mark.slow
def test_commands_txt_holds_every_bus_argument(lockstep_run: dict[str, Any]) -> None:
    """A pasted command line lands on the same bus: the port from CAN_CONFIG is on it."""
    from firmware_py.__main__ import build_parser as controller_parser
    from plant_emulator.__main__ import build_parser as emulator_parser

    env = lockstep_run["env"]
    port = json.loads(env["CAN_CONFIG"])["port"]
    lines = [line for line in (lockstep_run["out"] / "commands.txt").read_text().splitlines()
             if line and not line.startswith("#")]
    assert len(lines) == 2
    for line, parser in zip(lines, (controller_parser(), emulator_parser()), strict=True):
        argv = shlex.split(line)[3:]  # python -m MODULE
        args = parser.parse_args(argv)
        assert (args.interface, args.channel) == ("udp_multicast", env["CAN_CHANNEL"])
        assert args.bus_kwargs == {"port": port}
        assert not any(os.path.isabs(a) for a in argv), "paths are relative to the run folder"


def test_configured_bus_keeps_the_port_from_can_conf_and_can_config(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    for var in ("CAN_INTERFACE", "CAN_CHANNEL", "CAN_BITRATE", "CAN_CONFIG"):
        monkeypatch.delenv(var, raising=False)
    monkeypatch.setenv("HOME", str(tmp_path))
    monkeypatch.chdir(tmp_path)
    (tmp_path / "can.conf").write_text(
        "[default]\ninterface = udp_multicast\nchannel = 239.1.2.3\nport = 45678\n")
    config = configured_bus()
    assert config is not None
    args = bus_arguments(config)
    assert args[:4] == ["-i", "udp_multicast", "-c", "239.1.2.3"]
    assert args[4:] == ["--bus-kwargs", "port=45678"]
    monkeypatch.setenv("CAN_CONFIG", json.dumps({"port": 50001}))
    config = configured_bus()
    assert config is not None and "port=50001" in bus_arguments(config)


# ---------------------------------------------------------------- run folders
def test_rerun_keeps_the_previous_run_as_prev(tmp_path: Path) -> None:
    toml = _scenario(tmp_path, "short")
    first = _scenario(tmp_path / "f", "short", f2=50.0)  # a different run: it falls
    assert _etwrv("run", str(first), "--mode", "inprocess", "--out", "out",
                  cwd=tmp_path).returncode == EXIT_FELL_OR_FAULT
    (tmp_path / "out" / "stale.txt").write_text("from the first run")
    proc = _etwrv("run", str(toml), "--mode", "inprocess", "--out", "out", cwd=tmp_path)
    assert proc.returncode == EXIT_OK and "the previous run is now out.prev" in proc.stdout
    assert json.loads((tmp_path / "out" / "metrics.json").read_text())["balanced"] is True
    assert not (tmp_path / "out" / "stale.txt").exists()  # no file of another run
    assert json.loads((tmp_path / "out.prev" / "metrics.json").read_text())["balanced"] is False
    assert (tmp_path / "out.prev" / "stale.txt").exists()
    assert not list(tmp_path.glob(".out.partial-*"))
    # Once more: the older .prev goes, the one before replaces it.
    assert _etwrv("run", str(toml), "--mode", "inprocess", "--out", "out",
                  cwd=tmp_path).returncode == EXIT_OK
    assert json.loads((tmp_path / "out.prev" / "metrics.json").read_text())["balanced"] is True


def test_a_closed_pipe_is_not_an_error(tmp_path: Path) -> None:
    """`etwrv run ... | head`: the reader is gone before the summary is printed."""
    toml = _scenario(tmp_path, "short")
    read_fd, write_fd = os.pipe()
    os.close(read_fd)  # nobody reads: the first write gets EPIPE
    proc = subprocess.run([sys.executable, "-m", "etwrv", "run", str(toml), "--mode",
                           "inprocess", "--out", "out"], cwd=tmp_path, stdout=write_fd,
                          stderr=subprocess.PIPE, text=True, timeout=300)
    os.close(write_fd)
    assert proc.returncode == EXIT_OK, proc.stderr
    assert "Traceback" not in proc.stderr and "Broken pipe" not in proc.stderr
    assert (tmp_path / "out" / "metrics.json").is_file()
