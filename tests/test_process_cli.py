"""The two process CLIs (etwrv-controller, etwrv-emulator) and the compose report: range checks
are exit 2 with one line, --version from the package metadata, help with default and unit,
defaults read from the dataclasses, and a report whose exit status agrees with the controller."""

from __future__ import annotations

import argparse
import json
import random
import shutil
import subprocess
import sys
from importlib import metadata
from pathlib import Path

import pytest
from tool_module import load_tool

from etwrv.cli import build_parser as etwrv_parser
from firmware_py.__main__ import build_parser as controller_parser
from firmware_py.__main__ import main as controller_main
from firmware_py.app import AppConfig
from firmware_py.safety import SafetyConfig
from plant_emulator.__main__ import build_parser as emulator_parser
from plant_emulator.__main__ import main as emulator_main
from plant_emulator.app import EmulatorConfig

REPO = Path(__file__).resolve().parent.parent
VERSION = metadata.version("etwrv")


@pytest.mark.parametrize("argv", [
    ["--vel-limit-turns-s", "-1"],
    ["--rate-hz", "0"],
    ["--max-runtime-s", "-1"],
    ["--sync-timeout-s", "nan"],
    ["--sensor-timeout-cycles", "0"],
    ["--left-node", "99"],
])
def test_controller_range_checks_are_exit_2(argv: list[str],
                                            capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exc:
        controller_main(["-i", "virtual", *argv])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert f"argument {argv[0]}" in err and "Traceback" not in err


def test_controller_settings_the_app_refuses_are_exit_2(
        capsys: pytest.CaptureFixture[str]) -> None:
    """Checks that only the dataclasses make (node IDs equal or beyond the codec's range)."""
    for argv in (["--left-node", "1", "--right-node", "1"], ["--left-node", "11"]):
        assert controller_main(["-i", "virtual", "--no-realtime", *argv]) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and "node" in err and "Traceback" not in err


@pytest.mark.parametrize("argv", [
    ["--left-node", "99"],
    ["--watchdog-timeout-s", "-1"],
    ["--duration-s", "-1"],
    ["--stand-timeout-s", "0"],
    ["--tail-s", "-0.5"],
])
def test_emulator_range_checks_are_exit_2(argv: list[str],
                                          capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exc:
        emulator_main(["-i", "virtual", "--scenario", "fig4", *argv])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert f"argument {argv[0]}" in err and "Traceback" not in err


def test_emulator_node_beyond_the_codec_is_exit_2(capsys: pytest.CaptureFixture[str]) -> None:
    assert emulator_main(["-i", "virtual", "--scenario", "fig4", "--left-node", "12"]) == 2
    err = capsys.readouterr().err
    assert "node_id 12 out of range" in err and "Traceback" not in err


def test_bus_errors_are_one_line_exit_2(capsys: pytest.CaptureFixture[str]) -> None:
    """A SocketCAN interface that is not there: no AF_CAN here, no such device elsewhere."""
    assert controller_main(["-i", "socketcan", "-c", "nosuchcan9", "--no-realtime"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("etwrv-controller: error: cannot open the CAN bus socketcan nosuchcan9")
    assert err.count("\n") == 1 and ("AF_CAN" in err or "no such network interface" in err)
    assert emulator_main(["-i", "socketcan", "-c", "nosuchcan9", "--scenario", "fig4"]) == 2
    assert "cannot open the CAN bus socketcan nosuchcan9" in capsys.readouterr().err


def test_version_from_the_package_metadata() -> None:
    for prog in ("etwrv", "etwrv-controller", "etwrv-emulator"):
        exe = Path(sys.executable).with_name(prog)
        cmd = [str(exe)] if exe.exists() else [shutil.which(prog) or prog]
        out = subprocess.run([*cmd, "--version"], capture_output=True, text=True, timeout=120)
        assert out.returncode == 0, out.stderr
        assert out.stdout.strip() == f"{prog} {VERSION}"


def _options(parser: argparse.ArgumentParser) -> list[argparse.Action]:
    return [a for a in parser._actions
            if a.option_strings and a.help != argparse.SUPPRESS
            and not isinstance(a, argparse._HelpAction | argparse._VersionAction)]


def test_every_flag_has_help_and_its_default_shown() -> None:
    subparsers = next(a for a in etwrv_parser()._actions
                      if isinstance(a, argparse._SubParsersAction))
    parsers = [controller_parser(), emulator_parser(), *subparsers.choices.values()]
    for parser in parsers:
        formatted = parser.format_help()
        for action in _options(parser):
            assert action.help, f"{parser.prog} {action.option_strings[0]}: no help text"
        if parser.formatter_class is argparse.ArgumentDefaultsHelpFormatter:
            assert "(default:" in formatted
        else:
            pytest.fail(f"{parser.prog}: defaults are not shown in --help")


def test_cli_defaults_are_the_dataclass_defaults() -> None:
    ctrl = controller_parser().parse_args([])
    app, safety = AppConfig(), SafetyConfig()
    for name in ("rate_hz", "trigger", "controller", "backend", "left_node", "right_node",
                 "status_rate_hz", "vel_limit_turns_s", "sync_timeout_s", "max_runtime_s"):
        assert getattr(ctrl, name) == getattr(app, name), name
    assert ctrl.arming_timeout_s == safety.arming_timeout_s
    # No --sensor-timeout-cycles: SafetyConfig's ride-through intervals, from the physics.
    assert ctrl.sensor_timeout_cycles is None
    assert safety.imu_ride_through_s == safety.encoder_ride_through_s == 0.2
    emu = emulator_parser().parse_args(["--scenario", "fig4"])
    cfg = EmulatorConfig()
    assert (emu.left_node, emu.right_node) == cfg.nodes
    for name in ("mode", "watchdog_timeout_s", "lockstep_timeout_s", "stand_timeout_s",
                 "duration_s", "tail_s"):
        assert getattr(emu, name) == getattr(cfg, name), name


@pytest.mark.slow
def test_emulator_says_why_it_exits_3_without_verbose(tmp_path: Path) -> None:
    rng = random.Random()
    group = f"239.{rng.randint(1, 254)}.{rng.randint(1, 254)}.{rng.randint(1, 254)}"
    proc = subprocess.run(
        [sys.executable, "-m", "plant_emulator", "-i", "udp_multicast", "-c", group,
         "--bus-kwargs", f"port={rng.randint(20000, 60000)}", "--scenario", "fig4",
         "--mode", "lockstep", "--stand-timeout-s", "0.3"],
        capture_output=True, text=True, timeout=120, cwd=tmp_path)
    assert proc.returncode == 3
    assert "no controller on the bus" in proc.stderr and "etwrv-controller" in proc.stderr
    assert "Traceback" not in proc.stderr


# ---------------------------------------------------------------- compose report
def _compose_run() -> object:
    return load_tool("compose_run")


@pytest.fixture(scope="module")
def finished_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The files a compose run leaves in its shared folder: those of a lockstep run (fig4 cut
    to 1 s). The controller's wall-clock sync timeout is widened: on this shared machine at
    load ~10 one sample once waited > 0.5 s and the run fell, which is not what is tested."""
    from etwrv.runners.twoprocess import run_two_process
    from plant_emulator.scenario import load_scenario

    out = tmp_path_factory.mktemp("compose") / "runs"
    text = (REPO / "plant_emulator" / "scenarios" / "fig4.toml").read_text(encoding="utf-8")
    toml = out.parent / "short.toml"
    toml.write_text(text.replace("duration_s = 5.0", "duration_s = 1.0"), encoding="utf-8")
    metrics = run_two_process(load_scenario(toml), "lockstep", out_dir=out, progress=False,
                              controller_args=("--sync-timeout-s", "5"), write_plot=False)
    assert metrics["balanced"] is True, metrics["faults"]
    return out


@pytest.mark.slow
def test_report_exit_status_agrees_with_the_controller(
        finished_run: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    report = _compose_run().main  # type: ignore[attr-defined]
    folder = tmp_path / "runs"
    shutil.copytree(finished_run, folder)
    assert report(["report", "--out", str(folder), "--mode", "lockstep"]) == 0
    assert "balanced (exit 0)" in capsys.readouterr().err
    # The controller latched a fault and exited 3 (e.g. sensors gone after the emulator
    # ended): the report says 3 too, and why.
    stats_file = folder / "controller_stats.json"
    stats = json.loads(stats_file.read_text())
    stats.update(exit_code=3, fault_bits=0x28, state="FAULT")
    stats_file.write_text(json.dumps(stats))
    assert report(["report", "--out", str(folder), "--mode", "lockstep"]) == 3
    assert "the controller exited 3" in capsys.readouterr().err
    # A missing result file: 2, one line.
    (folder / "emulator.json").unlink()
    assert report(["report", "--out", str(folder), "--mode", "lockstep"]) == 2
