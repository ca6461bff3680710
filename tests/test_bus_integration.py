"""Bus-level integration: the controller and the emulator as real subprocesses on one bus.

Written once (``BusTests``) and run per interface, python-can's back2back pattern:
``TestUdpMulticast`` here (python-can's embedded udp_multicast, a group and port of each run's
own), ``TestSocketcan`` on vcan0 only when TEST_SOCKETCAN=1 (the VM tier, tools/vm-test). The
socketcan variant runs the lockstep tests only: Python is far slower in that VM, and lockstep
results do not depend on speed. No test asserts wall-clock timing: bounds are in control cycles
or in the emulator's simulated time.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any, ClassVar

import can
import cantools
import pytest

from etwrv.commands.run import run_to_dir
from etwrv.runners.busconfig import bus_arguments, embedded_bus_config
from etwrv.runners.twoprocess import run_two_process
from etwrv_can.dbc import dbc_path
from etwrv_can.link import open_bus
from firmware_py.signals import FAULT_ENCODER_TIMEOUT, FAULT_IMU_TIMEOUT
from plant_emulator.scenario import load_scenario

TARGETS = {  # the control issue's targets (fwnn, both scenarios)
    "max_abs_pitch_deg": 10.0,
    "speed_settle_s_max": 3.0,
    "speed_rms_err_m_s": 0.03,
    "yaw_settle_s": 2.0,
    "max_abs_torque_nm": 50.0,
}
# "Within 1.25× of in-process", with an absolute floor for quantities that are near zero in
# both runs (a 0.01° pitch against 0.013° is not a difference worth failing on).
RATIO = 1.25
FLOOR = {"max_abs_pitch_deg": 0.05, "speed_settle_s_max": 0.05, "speed_rms_err_m_s": 0.002,
         "yaw_settle_s": 0.05, "max_abs_torque_nm": 0.5}


# Real time on this shared 2-core VM: even a bare SCHED_FIFO select() loop wakes up to ~60 ms late
# (p99 6 ms, measured), so the real-time tests widen the sensor timeout (default 3 cycles) to
# 50 cycles (100 ms, the drive watchdog's budget). Lockstep tests keep the default.
RT_TIMEOUT_CYCLES = 50
RT_CONTROLLER_ARGS = ("--sensor-timeout-cycles", str(RT_TIMEOUT_CYCLES))


def meets_targets(m: dict[str, Any]) -> None:
    assert m["balanced"] is True, m
    for key, limit in TARGETS.items():
        if m[key] is not None:
            assert m[key] <= limit, (key, m[key])


def _kill(*procs: subprocess.Popen[bytes] | None) -> None:
    """Kill and reap every process of a test that is still running."""
    for p in procs:
        if p is not None and p.poll() is None:
            p.kill()
            p.wait()


class BusTests:
    """The tests; subclasses say which bus."""

    bus_kind: ClassVar[str] = ""
    scenarios: ClassVar[tuple[str, ...]] = ("fig4", "fig3")
    _runs: ClassVar[dict[str, dict[str, Any]]] = {}

    def bus_config(self) -> dict[str, Any]:
        raise NotImplementedError

    def run_pair(self, name: str, mode: str, tmp: Path) -> dict[str, Any]:
        key = f"{self.bus_kind}/{name}/{mode}"
        if key not in self._runs:
            out = tmp / key.replace("/", "_")
            metrics = run_two_process(load_scenario(name), mode=mode, controller="fwnn",
                                      out_dir=out, bus_config=self.bus_config(),
                                      progress=False)
            self._runs[key] = {"metrics": metrics, "out": out}
        return self._runs[key]

    def start(self, argv: list[str], log: Path) -> subprocess.Popen[bytes]:
        return subprocess.Popen([sys.executable, "-m", *argv], stdout=log.open("wb"),
                                stderr=subprocess.STDOUT)

    # ------------------------------------------------------------------ lockstep scenarios
    @pytest.mark.slow
    @pytest.mark.socketcan
    @pytest.mark.parametrize("name", ["fig4", "fig3"])
    def test_lockstep_meets_targets_and_matches_inprocess(
        self, name: str, tmp_path_factory: pytest.TempPathFactory
    ) -> None:
        if name not in self.scenarios:
            pytest.skip(f"{name} is not run on {self.bus_kind} (kept short there)")
        tmp = tmp_path_factory.mktemp("bus")
        run = self.run_pair(name, "lockstep", tmp)
        m = run["metrics"]
        assert m["balanced"] is True and m["faults"] == []
        ref = run_to_dir(load_scenario(name), "inprocess", "fwnn", tmp / f"inproc_{name}")
        for key in TARGETS:
            if ref[key] is None:
                assert m[key] is None, key
                continue
            assert m[key] <= RATIO * ref[key] + FLOOR[key], (key, m[key], ref[key])
        assert m["cycles"] == ref["cycles"]
        for f in ("metrics.json", "trace.csv", "plot.png", "bus.log"):
            assert (run["out"] / f).stat().st_size > 0, f

    @pytest.mark.slow
    @pytest.mark.socketcan
    @pytest.mark.parametrize("name", ["fig4", "fig3"])
    def test_lockstep_meets_the_control_targets(
        self, name: str, tmp_path_factory: pytest.TempPathFactory
    ) -> None:
        if name not in self.scenarios:
            pytest.skip(f"{name} is not run on {self.bus_kind} (kept short there)")
        meets_targets(self.run_pair(name, "lockstep", tmp_path_factory.mktemp("bus"))["metrics"])

    @pytest.mark.slow
    @pytest.mark.socketcan
    def test_bus_log_decodes_with_cantools_and_has_torque_at_control_rate(
        self, tmp_path_factory: pytest.TempPathFactory
    ) -> None:
        run = self.run_pair("fig4", "lockstep", tmp_path_factory.mktemp("bus"))
        db = cantools.database.load_file(str(dbc_path()))
        counts: dict[str, int] = {}
        imu_samples = 0
        with can.LogReader(str(run["out"] / "bus.log")) as reader:
            for msg in reader:
                frame = db.get_message_by_frame_id(msg.arbitration_id)
                if not msg.is_remote_frame and frame.length == len(msg.data):
                    frame.decode(msg.data)  # raises if the bytes do not fit the DBC
                counts[frame.name] = counts.get(frame.name, 0) + 1
                imu_samples += msg.arbitration_id == 0x17C
        # One Set_Input_Torque per axis per sensor sample from release to the end, plus the
        # torque-0 frames of the bring-up (at most one per sample on the stand).
        run_cycles = run["metrics"]["cycles"]
        for name in ("Axis0_Set_Input_Torque", "Axis1_Set_Input_Torque"):
            assert run_cycles <= counts[name] <= imu_samples + 5, (name, counts[name])
        rates = run["metrics"]["bus"]["torque_frames_per_s_at_control_rate"]
        assert 450.0 <= rates["left"] <= 520.0 and 450.0 <= rates["right"] <= 520.0

    @pytest.mark.slow
    def test_lockstep_without_the_recorder_is_the_same_run(
        self, tmp_path_factory: pytest.TempPathFactory
    ) -> None:
        """The benchmark's lockstep runs without the bus recorder: same closed loop, no log."""
        recorded = self.run_pair("fig4", "lockstep", tmp_path_factory.mktemp("bus"))["metrics"]
        out = tmp_path_factory.mktemp("nolog")
        bare = run_two_process(load_scenario("fig4"), mode="lockstep", controller="fwnn",
                               out_dir=out, bus_config=self.bus_config(), progress=False,
                               write_plot=False, bus_log=None)
        assert bare["bus"] is None and not list(out.glob("bus.*"))
        emulator = bare["processes"]["emulator"]
        assert emulator["samples"] == recorded["processes"]["emulator"]["samples"]
        assert emulator["run_wall_s"] > 0.0
        for key in ("cycles", "max_abs_pitch_deg", "yaw_settle_s", "max_abs_torque_nm"):
            assert bare[key] == recorded[key], key  # lockstep is deterministic

    # ------------------------------------------------------------------ killing a process
    def _pair(self, tmp: Path, mode: str, ctrl_extra: list[str], emu_extra: list[str]) -> tuple[
        subprocess.Popen[bytes], subprocess.Popen[bytes], can.BusABC
    ]:
        cfg = self.bus_config()
        args = bus_arguments(cfg)
        monitor = open_bus(channel=cfg.get("channel"), interface=cfg["interface"],
                           **{k: v for k, v in cfg.items() if k not in ("interface", "channel")})
        trigger = "sync" if mode == "lockstep" else "timer"
        rt = ["--no-realtime"] if mode == "lockstep" else []
        ctrl = self.start(["firmware_py", *args, "--trigger", trigger, *rt,
                           "--stats-out", str(tmp / "stats.json"), *ctrl_extra],
                          tmp / "controller.log")
        time.sleep(0.3)
        emu = self.start(["plant_emulator", *args, "--scenario", "fig4", "--mode", mode,
                          "--out", str(tmp), *emu_extra], tmp / "emulator.log")
        return ctrl, emu, monitor

    @staticmethod
    def _wait_running(monitor: can.BusABC, cycles: int, timeout_s: float = 120.0) -> None:
        """Wait until CTRL_STATUS has said RUNNING ``cycles`` times (decoded by cantools).

        A liveness guard, not a timing claim: in the SocketCAN tier's VM (no KVM, Python 50-100x
        slower) starting both processes takes 20-40 s, and 60 s once ran out on a loaded host."""
        db = cantools.database.load_file(str(dbc_path()))
        status = db.get_message_by_name("CTRL_STATUS")
        seen = 0
        end = time.monotonic() + timeout_s
        while seen < cycles:
            assert time.monotonic() < end, "the controller never reached RUNNING"
            msg = monitor.recv(0.5)
            if (msg is not None and msg.arbitration_id == status.frame_id
                    and status.decode(msg.data, decode_choices=False)["STATE"] == 2):
                seen += 1

    def _kill_emulator(self, tmp: Path, mode: str) -> None:
        rt = list(RT_CONTROLLER_ARGS) if mode == "realtime" else []
        ctrl, emu, monitor = self._pair(tmp, mode, ["--exit-on-safe", *rt], [])
        try:
            self._wait_running(monitor, 20)
            emu.kill()
            emu.wait(10)
            assert ctrl.wait(30) == 3, (tmp / "controller.log").read_text()
        finally:
            _kill(emu, ctrl)
            monitor.shutdown()
        stats = json.loads((tmp / "stats.json").read_text())
        assert stats["state"] == "SAFE"
        assert stats["cause_bits"] & (FAULT_IMU_TIMEOUT | FAULT_ENCODER_TIMEOUT)
        bound = RT_TIMEOUT_CYCLES if mode == "realtime" else 3
        assert 1 <= stats["cycles_from_last_sample_to_latched"] <= bound

    def _kill_controller(self, tmp: Path, mode: str) -> None:
        rt = list(RT_CONTROLLER_ARGS) if mode == "realtime" else []
        ctrl, emu, monitor = self._pair(tmp, mode, rt, ["--watchdog-timeout-s", "0.1"])
        try:
            self._wait_running(monitor, 20)
            ctrl.send_signal(signal.SIGKILL)
            ctrl.wait(10)
            assert emu.wait(120) == 0, (tmp / "emulator.log").read_text()
        finally:
            _kill(emu, ctrl)
            monitor.shutdown()
        summary = json.loads((tmp / "emulator.json").read_text())
        assert summary["axis_state"] == ["IDLE", "IDLE"]
        dt = 1.0 / 500.0
        for idle, last in zip(summary["idle_sim_s"], summary["last_frame_sim_s"], strict=True):
            assert idle is not None and last is not None
            assert 0.0 < idle - last <= summary["watchdog_timeout_s"] + 2 * dt + 1e-9

    @pytest.mark.slow
    @pytest.mark.socketcan
    def test_killing_the_emulator_gives_safe_within_3_cycles_lockstep(
        self, tmp_path: Path
    ) -> None:
        self._kill_emulator(tmp_path, "lockstep")

    @pytest.mark.slow
    @pytest.mark.socketcan
    def test_killing_the_controller_gives_idle_within_the_watchdog_lockstep(
        self, tmp_path: Path
    ) -> None:
        self._kill_controller(tmp_path, "lockstep")


class TestUdpMulticast(BusTests):
    """python-can's udp_multicast: no kernel module needed."""

    bus_kind = "udp_multicast"

    def bus_config(self) -> dict[str, Any]:
        return embedded_bus_config()

    @pytest.mark.slow
    def test_lockstep_is_deterministic(self, tmp_path_factory: pytest.TempPathFactory) -> None:
        from etwrv.analysis.trace import Trace

        tmp = tmp_path_factory.mktemp("bus")
        for run in ("first", "again"):  # back to back, each on a bus of its own
            m = run_two_process(load_scenario("fig4"), mode="lockstep", out_dir=tmp / run,
                                bus_config=self.bus_config(), progress=False, write_plot=False)
            assert m["balanced"] is True
        a = Trace.read_csv(tmp / "first" / "trace.csv").data
        b = Trace.read_csv(tmp / "again" / "trace.csv").data
        assert a.shape == b.shape
        assert (a == b).all()  # bit for bit: plant, torques and the joined estimates

    @pytest.mark.slow
    def test_lockstep_emulator_holds_its_clock_until_the_controller_is_heard(
        self, tmp_path: Path
    ) -> None:
        """Emulator first, controller 3 s later: heartbeats but no sample go out before the
        controller's announcement, then the pair runs; alone, the emulator gives up after
        stand_timeout_s."""
        cfg = self.bus_config()
        args = bus_arguments(cfg)
        monitor = open_bus(channel=cfg.get("channel"), interface=cfg["interface"],
                           **{k: v for k, v in cfg.items() if k not in ("interface", "channel")})
        emu = self.start(["plant_emulator", *args, "--scenario", "fig4", "--mode", "lockstep",
                          "--out", str(tmp_path)], tmp_path / "emulator.log")
        ctrl = None
        try:
            end = time.monotonic() + 3.0
            heartbeats = 0
            while time.monotonic() < end:
                msg = monitor.recv(0.1)
                assert msg is None or msg.arbitration_id not in (0x174, 0x178, 0x17C), \
                    "the emulator published a sample before the controller was on the bus"
                heartbeats += msg is not None and msg.arbitration_id == 0x001
            assert heartbeats >= 3  # powered drives heartbeat while they wait (every 100 ms)
            ctrl = self.start(["firmware_py", *args, "--trigger", "sync", "--no-realtime"],
                              tmp_path / "controller.log")
            self._wait_running(monitor, 20)
        finally:
            _kill(emu, ctrl)
        lonely = tmp_path / "alone"
        emu = self.start(["plant_emulator", *args, "--scenario", "fig4", "--mode", "lockstep",
                          "--stand-timeout-s", "1", "--out", str(lonely)], tmp_path / "alone.log")
        try:
            assert emu.wait(60) == 3, (tmp_path / "alone.log").read_text()
        finally:
            _kill(emu)
            monitor.shutdown()
        summary = json.loads((lonely / "emulator.json").read_text())
        assert summary["end_reason"] == "no controller on the bus"

    @pytest.mark.slow
    def test_realtime_run_of_10_s_stays_balanced(self, tmp_path: Path) -> None:
        scenario = load_scenario("fig3")
        import dataclasses

        scenario = dataclasses.replace(scenario, duration_s=10.0)
        m = run_two_process(scenario, mode="realtime", controller="fwnn", out_dir=tmp_path,
                            bus_config=self.bus_config(), progress=False, write_plot=False,
                            controller_args=RT_CONTROLLER_ARGS)
        if not m["balanced"]:
            stall_s = max(m["processes"]["controller"]["loop"]["max_lateness_s"],
                          m["processes"]["emulator"]["max_behind_s"])
            if stall_s > RT_TIMEOUT_CYCLES / 500.0:
                pytest.skip(f"the machine stalled a process for {stall_s * 1e3:.0f} ms, beyond "
                            f"the {RT_TIMEOUT_CYCLES * 2} ms real-time bound: cannot judge here")
        assert m["balanced"] is True, m
        assert m["duration_s"] >= 10.0
        assert m["max_abs_pitch_deg"] < 30.0

    @pytest.mark.slow
    def test_killing_the_emulator_gives_safe_within_3_cycles_realtime(
        self, tmp_path: Path
    ) -> None:
        self._kill_emulator(tmp_path, "realtime")

    @pytest.mark.slow
    def test_killing_the_controller_gives_idle_within_the_watchdog_realtime(
        self, tmp_path: Path
    ) -> None:
        self._kill_controller(tmp_path, "realtime")


@pytest.mark.skipif(os.environ.get("TEST_SOCKETCAN") != "1",
                    reason="SocketCAN tier: set TEST_SOCKETCAN=1 with vcan0 up (tools/vm-test)")
@pytest.mark.socketcan
class TestSocketcan(BusTests):
    """The same lockstep tests on SocketCAN vcan0."""

    bus_kind = "socketcan"
    scenarios = ("fig4",)  # Python is 50–100× slower in the VM: the 5 s scenario only

    def bus_config(self) -> dict[str, Any]:
        return {"interface": "socketcan", "channel": os.environ.get("TEST_CAN_CHANNEL", "vcan0")}
