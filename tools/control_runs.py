"""The in-process closed loops behind docs/control.md and docs/fixed_point.md, and their record
under docs/data/control-GROUP-<UTC start>.json (run by ``python tools/control_doc.py record
GROUP``; tools/control_doc.py renders the pages from the records).

Groups: ``results`` (fig3 and fig4 on the shipped seeds, the three plant cases, the three
controllers, fwnn also on the fixed-point backend, and the float/fixed tracking figures),
``seeds`` (fwnn and fbfn over noise seeds 1–40, lqr on fig3 over 1–12), ``designs`` (fig3 fwnn
under the design variants of control.md §4 over seeds 1–12), ``yawsweep`` (the yaw-gain sweep,
etwrv/sweeps/yaw_gain.py). Every run is the default ``ControlConfig`` with the scenario's
geometry (etwrv.runners.controlconfig), as ``etwrv compare --mode inprocess`` runs it.
"""

from __future__ import annotations

import dataclasses
import json
import multiprocessing
import sys
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent))
from docrun import ROOT, git, load_summary, loadavg, machine, stamp, utc_now

DATA = ROOT / "docs" / "data"
GROUPS = ("results", "seeds", "designs", "yawsweep")
CASES: dict[str, dict[str, float]] = {
    "nominal": {}, "load40": {"load_mass_kg": 40.0}, "friction005": {"ground_friction": 0.05}}
CASE_TEXT = {"nominal": "+20 kg, b 0.03", "load40": "+40 kg", "friction005": "b = 0.05"}
CONTROLLERS = ("fwnn", "fbfn", "lqr")
KEPT = ("balanced", "faults", "max_abs_pitch_deg", "speed_settle_s_max", "speed_rms_err_m_s",
        "yaw_settle_s", "max_abs_torque_nm")
SEEDS = tuple(range(1, 41))
DESIGN_SEEDS = tuple(range(1, 13))
# The design variants of control.md §4 (ControlConfig overrides on top of the defaults).
_BEFORE = {"ref_torque_per_lean_nm_rad": 0.0, "ref_torque_per_pitch_accel_nm_s2_rad": 0.0,
           "ref_start_from_state": 0, "ramp_integral_threshold_m_s": 0.12, "ky": 5.0}
DESIGNS: tuple[tuple[str, dict[str, float]], ...] = (
    ("before (a 0.33, threshold 0.12)", {**_BEFORE, "accel_limit_m_s2": 0.33}),
    ("+ bumpless start", {**_BEFORE, "accel_limit_m_s2": 0.33, "ref_start_from_state": 1}),
    ("+ bumpless, a 0.31", {**_BEFORE, "accel_limit_m_s2": 0.31, "ref_start_from_state": 1}),
    ("+ feed-forward, a 0.33 (no bumpless)",
     {"ramp_integral_threshold_m_s": 0.12, "ky": 5.0, "accel_limit_m_s2": 0.33,
      "ref_start_from_state": 0}),
    ("+ feed-forward + bumpless, a 0.33",
     {"ramp_integral_threshold_m_s": 0.12, "ky": 5.0, "accel_limit_m_s2": 0.33}),
    ("**+ feed-forward + bumpless, a 0.32, threshold 0.03 (the default)**", {}),
    ("+ feed-forward + bumpless, a 0.31", {"accel_limit_m_s2": 0.31}),
    ("+ feed-forward + bumpless, a 0.30", {"accel_limit_m_s2": 0.30}),
    ("the default with w = 6 rad/s", {"ref_filter_rad_s": 6.0}),
    ("the default with w = 7 rad/s", {"ref_filter_rad_s": 7.0}),
)
DEFAULT_DESIGN = 5  # the row of DESIGNS that is ControlConfig's defaults

# scenario, case, controller, seed (None: the scenario's), backend, design index
Key = tuple[str, str, str, int | None, str, int]



def _scenario(name: str, case: str, seed: int | None) -> Any:
    from plant_emulator.scenario import load_scenario

    sc = load_scenario(name)
    if seed is not None:
        sc = dataclasses.replace(sc, seed=seed)
    return sc.with_plant(**CASES[case]) if CASES[case] else sc


def run_one(key: Key) -> dict[str, Any]:
    """One in-process closed loop: the kept metrics of the run."""
    from etwrv.analysis.metrics import compute_metrics
    from etwrv.runners.controlconfig import default_control_config
    from etwrv.runners.inprocess import run_inprocess

    name, case, controller, seed, backend, design = key
    sc = _scenario(name, case, seed)
    overrides: dict[str, Any] = dict(DESIGNS[design][1])
    cfg = dataclasses.replace(default_control_config(sc, controller), **overrides)
    result = run_inprocess(sc, controller, config=cfg, backend=backend)
    m = compute_metrics(result.trace, sc, "inprocess", controller, faults=result.faults)
    return {"scenario": name, "case": case, "controller": controller, "seed": seed,
            "backend": backend, "design": design, **{k: m[k] for k in KEPT},
            **trace_figures(result.trace), "wall_time_s": round(result.wall_time_s, 3)}


def trace_figures(trace: Any) -> dict[str, float]:
    """What control.md states beyond the metrics, from one run's trace: the pitch estimate's
    error (rms, max, and when after release), the speed estimate's noise (last second, standard
    deviation of estimate − truth), the steady-state torque noise (last second, per
    wheel, deviation from a centred 50 ms mean, the larger wheel), the yaw overshoot beyond zero
    error and the peak yaw rate."""
    import numpy as np

    t = np.asarray(trace.column("t_s"))
    err = np.degrees(np.asarray(trace.column("est_pitch_rad"))
                     - np.asarray(trace.column("pitch_rad")))
    k = int(np.argmax(np.abs(err)))
    last = t >= t[-1] - 1.0
    window = np.ones(25) / 25.0
    noise = 0.0
    for col in ("torque_left_nm", "torque_right_nm"):
        x = np.asarray(trace.column(col))[last]
        dev = x[12:-12] - np.convolve(x, window, "valid")
        noise = max(noise, float(np.sqrt(np.mean(dev * dev))))
    speed_err = (np.asarray(trace.column("est_speed_m_s"))
                 - np.asarray(trace.column("speed_m_s")))[last]
    yaw_err = np.asarray(trace.column("yaw_err_rad"))
    return {"pitch_est_err_rms_deg": round(float(np.sqrt(np.mean(err * err))), 4),
            "pitch_est_err_max_deg": round(float(np.abs(err[k])), 4),
            "pitch_est_err_max_at_s": round(float(t[k] - t[0]), 3),
            "torque_noise_rms_nm": round(noise, 3),
            "speed_est_noise_m_s": round(float(np.std(speed_err)), 5),
            "yaw_overshoot_rad": round(float(max(0.0, -yaw_err.min())) if yaw_err[0] > 0
                                       else float(max(0.0, yaw_err.max())), 5),
            "peak_yaw_rate_rad_s": round(float(np.abs(np.asarray(
                trace.column("yaw_rate_rad_s"))).max()), 4)}


def _rms(x: Any) -> float:
    import numpy as np

    return float(np.sqrt(np.mean(np.asarray(x) ** 2)))


def fixed_tracking(name: str) -> dict[str, float]:
    """The float/fixed tracking figures of docs/fixed_point.md for one scenario (fwnn, shipped
    seed), computed as tests/test_fixed_step.py computes the quantities it bounds."""
    import numpy as np

    import etwrv.runners.inprocess as inprocess
    from etwrv.analysis.twins import record_step_inputs, replay_twins
    from etwrv.runners.controlconfig import default_control_config

    sc = _scenario(name, "nominal", None)
    cfg = default_control_config(sc, "fwnn")
    tracking = replay_twins(record_step_inputs(sc, cfg), cfg)
    flt = inprocess.run_inprocess(sc, "fwnn", config=cfg).trace
    fix = inprocess.run_inprocess(sc, "fwnn", config=cfg, backend="fixed").trace
    nudged = dataclasses.replace(cfg, wheel_radius_m=cfg.wheel_radius_m * (1.0 + 1e-6))
    own = inprocess.run_inprocess(sc, "fwnn", config=nudged).trace
    avg_rms = avg_max = raw_rms = own_rms = 0.0
    window = np.ones(25) / 25.0
    for col in ("torque_left_nm", "torque_right_nm"):
        x, y, z = (np.asarray(t.column(col)) for t in (flt, fix, own))
        k = min(len(x), len(y), len(z))
        avg = np.convolve(x[:k], window, "valid") - np.convolve(y[:k], window, "valid")
        avg_rms = max(avg_rms, _rms(avg))
        avg_max = max(avg_max, float(np.max(np.abs(avg))))
        raw_rms = max(raw_rms, _rms(x[:k] - y[:k]))
        own_rms = max(own_rms, _rms(x[:k] - z[:k]))
    return {"cycles": tracking.cycles, "step_max_torque_diff_nm": tracking.max_torque_diff_nm,
            "step_max_pitch_diff_rad": tracking.max_pitch_diff_rad, "closed_avg_rms_nm": avg_rms,
            "closed_avg_max_nm": avg_max, "closed_cycle_rms_nm": raw_rms,
            "float_sensitivity_rms_nm": own_rms}


def keys(group: str) -> list[Key]:
    if group == "results":
        return [(s, case, c, None, be, DEFAULT_DESIGN) for s in ("fig3", "fig4")
                for case in CASES
                for c in CONTROLLERS for be in (("float", "fixed") if c == "fwnn" and
                                                case == "nominal" else ("float",))]
    if group == "seeds":
        seeds: list[Key] = [(s, case, c, seed, "float", DEFAULT_DESIGN) for s in ("fig3", "fig4")
                            for case in CASES for c in ("fwnn", "fbfn") for seed in SEEDS]
        return seeds + [("fig3", case, "lqr", seed, "float", DEFAULT_DESIGN) for case in CASES
                        for seed in DESIGN_SEEDS]
    return [("fig3", case, "fwnn", seed, "float", d) for d in range(len(DESIGNS))
            for case in CASES for seed in DESIGN_SEEDS]


def _tracking(name: str) -> dict[str, Any]:
    return {"scenario": name, **fixed_tracking(name)}


def record_yawsweep(jobs: int) -> Path:
    """Run the yaw-gain sweep (etwrv/sweeps/yaw_gain.py) and commit its rows and its printed
    summary with their header under docs/data/."""
    import tempfile

    from docrun import run_recorded

    with tempfile.TemporaryDirectory(prefix="etwrv-yawsweep-") as tmp:
        out = Path(tmp) / "rows.jsonl"
        shown = f"python -m etwrv.sweeps.yaw_gain --jobs {jobs} --out rows.jsonl"
        proc, header = run_recorded([sys.executable, "-m", "etwrv.sweeps.yaw_gain", "--jobs",
                                     str(jobs), "--out", str(out)], shown)
        if proc.returncode != 0 or not out.is_file():
            sys.stderr.write(proc.stderr[-3000:])
            raise SystemExit(f"control_doc: `{shown}` exited {proc.returncode}; nothing recorded")
        rows = [json.loads(line) for line in out.read_text(encoding="utf-8").splitlines()]
    doc = {**header, "group": "yawsweep", "exit_status": proc.returncode,
           "recorded_by": f"python tools/control_doc.py record yawsweep --jobs {jobs}",
           "summary_printed": proc.stdout.strip().splitlines()[-1], "rows": rows}
    path = DATA / f"control-yawsweep-{stamp(header['date_start'])}.json"
    path.write_text(json.dumps(doc, indent=1, sort_keys=True) + "\n", encoding="utf-8")
    return path


def record(group: str, jobs: int) -> Path:
    """Run the group's closed loops and commit them with their header under docs/data/."""
    if group == "yawsweep":
        return record_yawsweep(jobs)
    start, load_start = utc_now(), loadavg()
    samples = [s for s in (load_start,) if s is not None]
    todo = keys(group)
    ctx = multiprocessing.get_context("spawn")
    with ProcessPoolExecutor(max(1, jobs), mp_context=ctx) as pool:
        runs = []
        for i, row in enumerate(pool.map(run_one, todo, chunksize=4)):
            runs.append(row)
            if i % 20 == 0 and (now := loadavg()) is not None:
                samples.append(now)
        tracking = list(pool.map(_tracking, ("fig3", "fig4"))) if group == "results" else []
    end_load = loadavg()
    samples += [s for s in (end_load,) if s is not None]
    shown = f"python tools/control_doc.py record {group} --jobs {jobs}"
    doc = {"command": shown, "date_start": start, "date_end": utc_now(),
           "commit": git("rev-parse", "HEAD"), "commit_subject": git("log", "-1", "--format=%s"),
           "dirty": bool(git("status", "--porcelain", "--", "firmware_py", "plant_emulator",
                             "etwrv", "etwrv_can", "dbc")),
           "machine": machine(), "load": {**load_summary(samples), "loadavg_start": load_start,
                                          "loadavg_end": end_load},
           "group": group, "runs": runs, "tracking": tracking}
    DATA.mkdir(parents=True, exist_ok=True)
    path = DATA / f"control-{group}-{stamp(start)}.json"
    path.write_text(json.dumps(doc, indent=1, sort_keys=True) + "\n", encoding="utf-8")
    return path
