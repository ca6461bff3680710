"""The compose files and the Dockerfile say what docs/deployment.md says, without docker.

Reads docker-compose.yml and docker-compose.drives.yml with PyYAML (anchors and merge keys
resolved as compose does), substitutes ``${VAR:-default}`` with its default, and checks the
services, the bus defaults, the capabilities and healthchecks, and that every command line the
files start parses with the real argument parser of the program it names. The compose tier
(tools/compose-test) runs the same files with docker; this test keeps them honest on any machine.
"""

from __future__ import annotations

import argparse
import re
import tomllib
from pathlib import Path
from typing import Any

import pytest
import yaml
from tool_module import load_tool

from firmware_py.__main__ import build_parser as controller_parser
from plant_emulator.__main__ import build_parser as emulator_parser

REPO = Path(__file__).resolve().parent.parent
_VAR = re.compile(r"\$\$|\$\{([A-Z0-9_]+)(?::?-([^}]*))?\}")


def _defaults(value: Any) -> Any:
    """Compose interpolation with an empty environment: ${X:-d} -> d, ${X} -> '', $$ -> $."""
    if isinstance(value, str):
        return _VAR.sub(lambda m: "$" if m.group(0) == "$$" else (m.group(2) or ""), value)
    if isinstance(value, list):
        return [_defaults(v) for v in value]
    if isinstance(value, dict):
        return {k: _defaults(v) for k, v in value.items()}
    return value


def _load(name: str) -> dict[str, Any]:
    document = yaml.safe_load((REPO / name).read_text())
    assert isinstance(document, dict) and "services" in document, name
    return dict(_defaults(document["services"]))


def _env(service: dict[str, Any]) -> dict[str, str | None]:
    env = service.get("environment", {})
    if isinstance(env, dict):
        return {k: (None if v is None else str(v)) for k, v in env.items()}
    pairs = [item.split("=", 1) for item in env]
    return {p[0]: (p[1] if len(p) == 2 else None) for p in pairs}


def _parse(parser: argparse.ArgumentParser, argv: list[str]) -> argparse.Namespace:
    """Parse like the program would; argparse's exit becomes a test failure with the message."""
    try:
        return parser.parse_args(argv)
    except SystemExit as exc:  # argparse exits on an unknown flag or a bad value
        raise AssertionError(f"{parser.prog} rejects {argv}") from exc


@pytest.fixture(scope="module")
def sim() -> dict[str, Any]:
    return _load("docker-compose.yml")


@pytest.fixture(scope="module")
def drives() -> dict[str, Any]:
    return _load("docker-compose.drives.yml")


def test_services_and_profiles(sim: dict[str, Any], drives: dict[str, Any]) -> None:
    assert {"vcan", "prepare", "emulator", "controller", "logger", "report"} <= set(sim)
    assert sim["logger"]["profiles"] == ["logger"]
    assert sim["report"]["profiles"] == ["report"]
    assert "profiles" not in sim["controller"] and "profiles" not in sim["emulator"]
    assert "emulator" not in drives and {"can0-check", "controller", "logger"} <= set(drives)
    for services in (sim, drives):
        for name, service in services.items():
            assert service["network_mode"] == "host", f"{name}: SocketCAN lives in the host netns"


def test_bus_defaults_come_from_python_can_variables(sim: dict[str, Any],
                                                     drives: dict[str, Any]) -> None:
    for name in ("vcan", "emulator", "controller", "logger"):
        env = _env(sim[name])
        assert env["CAN_INTERFACE"] == "socketcan" and env["CAN_CHANNEL"] == "vcan0", name
    raw = (REPO / "docker-compose.yml").read_text()
    assert "CAN_INTERFACE=${CAN_INTERFACE:-socketcan}" in raw
    assert "CAN_CHANNEL=${CAN_CHANNEL:-vcan0}" in raw
    env = _env(drives["controller"])
    assert env["CAN_INTERFACE"] == "socketcan" and env["CAN_CHANNEL"] == "can0"
    assert env["CAN_BITRATE"] == "1000000"
    # The bitrate the header tells the operator to set is the one the check expects.
    header = (REPO / "docker-compose.drives.yml").read_text()
    assert "type can bitrate 1000000" in header


def test_vcan_service_is_a_harmless_one_shot(sim: dict[str, Any]) -> None:
    vcan = sim["vcan"]
    assert vcan["cap_add"] == ["NET_ADMIN"]
    script = vcan["command"][0]
    assert "modprobe vcan" in script
    assert "ip link add dev" in script and "type vcan" in script and "ip link set up" in script
    assert 'if [ "${CAN_INTERFACE}" != socketcan ]' in script and "exit 0" in script
    for name in ("emulator", "controller", "logger"):
        assert sim[name]["depends_on"]["vcan"] == {"condition": "service_completed_successfully"}


def test_healthchecks_probe_the_bus(sim: dict[str, Any], drives: dict[str, Any]) -> None:
    for name, arbitration in (("emulator", "0x001"), ("controller", "0x300")):
        test = sim[name]["healthcheck"]["test"]
        assert test[:3] == ["CMD", "python", "-c"] and test[4] == arbitration, test
        compile(test[3], f"{name} healthcheck", "exec")  # the probe is valid Python
    assert sim["controller"]["depends_on"]["emulator"] == {"condition": "service_healthy"}
    compile(drives["controller"]["healthcheck"]["test"][3], "drives healthcheck", "exec")


def test_commands_parse_with_the_real_parsers(sim: dict[str, Any],
                                              drives: dict[str, Any]) -> None:
    ctrl = _parse(controller_parser(), sim["controller"]["command"][1:])
    assert ctrl.exit_on_safe and str(ctrl.stats_out).startswith("/runs/")
    emu = _parse(emulator_parser(), sim["emulator"]["command"][1:])
    assert emu.mode == "realtime" and str(emu.out) == "/runs"
    real = _parse(controller_parser(), drives["controller"]["command"][1:])
    assert real.trigger == "timer" and (real.left_node, real.right_node) == (0, 1)
    with (REPO / "pyproject.toml").open("rb") as f:
        scripts = set(tomllib.load(f)["project"]["scripts"])
    dockerfile = (REPO / "Dockerfile").read_text()
    for services in (sim, drives):
        for name, service in services.items():
            program = service.get("command", [""])[0]
            if service.get("entrypoint") or program == "python":
                continue
            assert program in scripts or f"/opt/etwrv/bin/{program}" in dockerfile, \
                f"{name}: {program} is neither a console script nor installed by the Dockerfile"


def test_controller_exit_and_results_are_visible(sim: dict[str, Any]) -> None:
    header = (REPO / "docker-compose.yml").read_text()
    assert "up --exit-code-from controller controller emulator" in header
    for name in ("prepare", "emulator", "controller", "logger", "report"):
        assert any(v.endswith(":/runs") for v in sim[name]["volumes"]), name
    assert sim["logger"]["stop_signal"] == "SIGINT"  # can.logger flushes on KeyboardInterrupt


def test_dockerfile_base_image_is_a_build_argument() -> None:
    lines = (REPO / "Dockerfile").read_text().splitlines()
    arg = lines.index("ARG BASE_IMAGE=python:3.11-slim")
    assert lines[arg + 1] == "FROM ${BASE_IMAGE}"
    assert not any(line.startswith("FROM") for line in lines[:arg])


def _compose_run_module() -> Any:
    """tools/compose_run.py (installed in the image as etwrv-compose-run), imported by path."""
    return load_tool("compose_run")


def test_prepare_writes_what_both_processes_accept(tmp_path: Path) -> None:
    from firmware_py.__main__ import load_control_config

    compose_run = _compose_run_module()
    stale = tmp_path / "metrics.json"
    stale.write_text("{}")
    written = compose_run.prepare("fig4", "fwnn", tmp_path)
    assert [p.name for p in written] == ["scenario.json", "controller_config.json"]
    assert not stale.exists(), "a result of an earlier run was left for the report to read"
    from etwrv.runners.controlconfig import default_control_config
    from plant_emulator.scenario import load_scenario

    shipped = load_scenario("fig4")
    # what etwrv-emulator --scenario reads: the same scenario, key for key
    assert load_scenario(tmp_path / "scenario.json") == shipped
    # what etwrv-controller --config reads: the configuration etwrv run would use
    assert load_control_config(tmp_path / "controller_config.json") == \
        default_control_config(shipped, "fwnn")


def test_report_without_a_run_is_a_clear_error(tmp_path: Path,
                                               capsys: pytest.CaptureFixture[str]) -> None:
    compose_run = _compose_run_module()
    compose_run.prepare("fig4", "fwnn", tmp_path)
    assert compose_run.main(["report", "--out", str(tmp_path)]) == 2
    assert "controller_stats.json" in capsys.readouterr().err
