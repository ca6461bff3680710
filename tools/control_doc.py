#!/usr/bin/env python3
"""The measured tables of docs/control.md and docs/fixed_point.md, rendered from committed runs,
so that no number in them is typed by hand:

    python tools/control_doc.py record results [--jobs 2]  # shipped seeds, 3 cases, float+fixed
    python tools/control_doc.py record seeds [--jobs 2]    # fig3/fig4 fwnn+fbfn, seeds 1–40
    python tools/control_doc.py record designs [--jobs 2]  # fig3 fwnn design variants, seeds 1–12
    python tools/control_doc.py record yawsweep [--jobs 2] # python -m etwrv.sweeps.yaw_gain
    python tools/control_doc.py doc                        # re-render the marked sections
    python tools/control_doc.py check                      # exit 1 when a section is stale

``record GROUP`` runs the group's in-process closed loops (etwrv.runners.inprocess, the default
``ControlConfig`` with the scenario's geometry, as ``etwrv compare --mode inprocess`` does) and
commits docs/data/control-GROUP-<UTC start>.json with the command, the dates, the commit, the
machine and the load. ``doc`` rebuilds every section between ``<!-- control:NAME -->`` and
``<!-- /control:NAME -->`` in the two pages from the newest file of each group;
tests/test_control_doc.py fails when a page differs from what this script renders.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import multiprocessing
import statistics
import sys
from collections.abc import Callable, Iterable, Sequence
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent))
from docrun import ROOT, git, load_summary, loadavg, machine, stamp, utc_now

DATA = ROOT / "docs" / "data"
PAGES = {"control": ROOT / "docs" / "control.md", "fixed": ROOT / "docs" / "fixed_point.md"}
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


# ---------------------------------------------------------------------------- measuring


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
    from etwrv.runners.controlconfig import default_control_config
    from firmware_py.control.step import ControlStep
    from firmware_py.fixed.step import FixedControlStep
    from firmware_py.signals import MEASUREMENT_FIELDS, Commands, Measurements, TorqueOutput

    sc = _scenario(name, "nominal", None)
    cfg = default_control_config(sc, "fwnn")
    log: list[tuple[int, tuple[float, ...], float, float, float]] = []

    class Recorder:
        def __init__(self, config: Any, controller: str, backend: str) -> None:
            self.inner = ControlStep(config, controller)

        def __getattr__(self, attr: str) -> Any:
            return getattr(self.inner, attr)

        def observe(self, m: Any, dt: float) -> None:
            log.append((0, tuple(getattr(m, s) for s in MEASUREMENT_FIELDS), 0.0, 0.0, dt))
            self.inner.observe(m, dt)

        def update(self, m: Any, c: Any, dt: float, out: Any) -> None:
            log.append((1, tuple(getattr(m, s) for s in MEASUREMENT_FIELDS), c.speed_cmd_m_s,
                        c.yaw_ref_rad, dt))
            self.inner.update(m, c, dt, out)

    original = inprocess.make_control_step
    inprocess.make_control_step = Recorder  # type: ignore[assignment]
    try:
        inprocess.run_inprocess(sc, "fwnn", config=cfg)
    finally:
        inprocess.make_control_step = original
    a, b = ControlStep(cfg, "fwnn"), FixedControlStep(cfg, "fwnn")
    m, c, oa, ob = Measurements(), Commands(), TorqueOutput(), TorqueOutput()
    worst = worst_pitch = 0.0
    cycles = 0
    for kind, values, speed, yaw, dt in log:
        for s, v in zip(MEASUREMENT_FIELDS, values, strict=True):
            setattr(m, s, v)
        if kind == 0:
            a.observe(m, dt)
            b.observe(m, dt)
            continue
        c.speed_cmd_m_s, c.yaw_ref_rad = speed, yaw
        a.update(m, c, dt, oa)
        b.update(m, c, dt, ob)
        cycles += 1
        worst = max(worst, abs(oa.torque_left_nm - ob.torque_left_nm),
                    abs(oa.torque_right_nm - ob.torque_right_nm))
        worst_pitch = max(worst_pitch, abs(a.pitch_rad - b.pitch_rad))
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
    return {"cycles": cycles, "step_max_torque_diff_nm": worst,
            "step_max_pitch_diff_rad": worst_pitch, "closed_avg_rms_nm": avg_rms,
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


# ---------------------------------------------------------------------------- rendering


def newest(group: str, data: Path = DATA) -> tuple[str, dict[str, Any]]:
    files = sorted(data.glob(f"control-{group}-*.json"))
    if not files:
        raise FileNotFoundError(f"no docs/data/control-{group}-*.json: run "
                                f"`python tools/control_doc.py record {group}`")
    return files[-1].name, json.loads(files[-1].read_text(encoding="utf-8"))


def source(name: str, doc: dict[str, Any]) -> str:
    """Where a group's figures come from, in one sentence."""
    one = (doc.get("load") or {}).get("loadavg_1m")
    load = f"1-min load {one['min']:.1f}–{one['max']:.1f}" if one else "load not sampled"
    dirty = " + uncommitted source changes" if doc.get("dirty") else ""
    return (f"`{doc['command']}`, {doc['date_start']}, code {str(doc['commit'])[:7]}{dirty}, "
            f"{doc['machine'].get('nproc', '?')} × {doc['machine'].get('cpu', '?')}, {load}; "
            f"[{name}](data/{name})")


_SUP = str.maketrans("-0123456789", "⁻⁰¹²³⁴⁵⁶⁷⁸⁹")


def sci(x: float, digits: int = 1) -> str:
    """1.4·10⁻⁶ for 1.36e-06."""
    mantissa, _, exponent = f"{x:.{digits}e}".partition("e")
    return f"{mantissa}·10{str(int(exponent)).translate(_SUP)}"


def _f(x: Any, fmt: str) -> str:
    return "—" if x is None else fmt.format(x)


def _pick(runs: Iterable[dict[str, Any]], **match: Any) -> list[dict[str, Any]]:
    return [r for r in runs if all(r[k] == v for k, v in match.items())]


def results_table(name: str, doc: dict[str, Any]) -> str:
    lines = [f"<!-- generated by `python tools/control_doc.py doc` from {name} -->",
             "| scenario | case | controller | balanced | max \\|θ_p\\| ° | speed settle s "
             "| speed RMS m/s | yaw settle s | max \\|C\\| N·m |", "|" + "---|" * 9]
    for r in _pick(doc["runs"], backend="float"):
        ok = "yes" if r["balanced"] and not r["faults"] else "**no**"
        pitch_fmt = "{:.3f}" if r["scenario"] == "fig3" else "{:.2f}"
        lines.append(f"| {r['scenario']} | {CASE_TEXT[r['case']]} | {r['controller']} | {ok} | "
                     f"{_f(r['max_abs_pitch_deg'], pitch_fmt)} | "
                     f"{_f(r['speed_settle_s_max'], '{:.3f}')} | "
                     f"{_f(r['speed_rms_err_m_s'], '{:.4f}')} | "
                     f"{_f(r['yaw_settle_s'], '{:.3f}' if r['scenario'] == 'fig4' else '{:.1f}')}"
                     f" | {_f(r['max_abs_torque_nm'], '{:.1f}')} |")
    lines += ["", *results_notes(doc["runs"]), "", f"Measured with {source(name, doc)}."]
    return "\n".join(lines)


TARGETS = (("max_abs_pitch_deg", 10.0, "max |θ_p|", "°"), ("speed_settle_s_max", 3.0,
                                                           "speed settle", " s"),
           ("speed_rms_err_m_s", 0.03, "speed RMS", " m/s"), ("yaw_settle_s", 2.0,
                                                             "yaw settle", " s"),
           ("max_abs_torque_nm", 50.0, "max |C|", " N·m"))


def misses(r: dict[str, Any]) -> list[str]:
    """The issue-4 targets one run misses, in words."""
    out = [] if r["balanced"] and not r["faults"] else ["not balanced"]
    for key, limit, text, unit in TARGETS:
        if r[key] is not None and r[key] > limit:
            out.append(f"{text} {r[key]:g}{unit} > {limit:g}{unit}")
    return out


def results_notes(runs: Sequence[dict[str, Any]]) -> list[str]:
    flt = _pick(runs, backend="float")
    missed = [f"{r['scenario']} {CASE_TEXT[r['case']]} {r['controller']} "
              f"({', '.join(misses(r))})" for r in flt if misses(r)]
    fig3 = {r["controller"]: r for r in _pick(flt, scenario="fig3", case="nominal")}
    fig4 = {r["controller"]: r for r in _pick(flt, scenario="fig4", case="nominal")}
    walls = {s: [r["wall_time_s"] for r in _pick(flt, scenario=s)] for s in ("fig3", "fig4")}
    f = fig3["fwnn"]
    pairs = [(r, _pick(flt, controller="fbfn", scenario=r["scenario"], case=r["case"])[0])
             for r in _pick(flt, controller="fwnn")]
    lower = sum(1 for a, b in pairs if a["speed_rms_err_m_s"] < b["speed_rms_err_m_s"])
    return [
        "- Runs that miss a target: " + ("; ".join(missed) if missed else "none") + ".",
        f"- fig3 fwnn: pitch-estimate error {f['pitch_est_err_rms_deg']:.2f}° rms, "
        f"{f['pitch_est_err_max_deg']:.2f}° max ({f['pitch_est_err_max_at_s']:.2f} s after "
        f"release); speed-estimate noise {f['speed_est_noise_m_s']:.4f} m/s (standard "
        "deviation of estimate − truth over the last second).",
        "- fig3 steady-state torque noise (last second, deviation from a centred 50 ms mean, the "
        "larger wheel): " + ", ".join(f"{c} {fig3[c]['torque_noise_rms_nm']:.1f}"
                                      for c in CONTROLLERS) + " N·m rms.",
        "- fig4 peak yaw rate " + ", ".join(f"{c} {fig4[c]['peak_yaw_rate_rad_s']:.2f}"
                                            for c in CONTROLLERS) + " rad/s; yaw overshoot "
        + ", ".join(f"{c} {fig4[c]['yaw_overshoot_rad'] * 1e3:.1f}" for c in CONTROLLERS)
        + " mrad.",
        f"- Speed RMS on the shipped seeds: the FWNN's is the lower one in {lower} of "
        f"{len(pairs)} cases.",
        f"- Wall time per run (this machine, while it ran): fig3 {min(walls['fig3']):.1f}–"
        f"{max(walls['fig3']):.1f} s, fig4 {min(walls['fig4']):.1f}–{max(walls['fig4']):.1f} s."]


def fixed_table(name: str, doc: dict[str, Any]) -> str:
    lines = [f"<!-- generated by `python tools/control_doc.py doc` from {name} -->",
             "| Scenario | Backend | balanced | max \\|pitch\\| ° | speed settle s | "
             "speed RMS m/s | yaw settle s | max \\|torque\\| N·m |", "|" + "---|" * 8]
    for r in _pick(doc["runs"], controller="fwnn", case="nominal"):
        ok = "yes" if r["balanced"] and not r["faults"] else "**no**"
        lines.append(f"| {r['scenario']} | {r['backend']} | {ok} | "
                     f"{_f(r['max_abs_pitch_deg'], '{:.3f}')} | "
                     f"{_f(r['speed_settle_s_max'], '{:.3f}')} | "
                     f"{_f(r['speed_rms_err_m_s'], '{:.4f}')} | "
                     f"{_f(r['yaw_settle_s'], '{:.3f}')} | "
                     f"{_f(r['max_abs_torque_nm'], '{:.1f}')} |")
    lines += ["", f"Measured with {source(name, doc)}."]
    return "\n".join(lines)


def tracking_table(name: str, doc: dict[str, Any]) -> str:
    t = {r["scenario"]: r for r in doc["tracking"]}
    f3, f4 = t["fig3"], t["fig4"]
    lines = [f"<!-- generated by `python tools/control_doc.py doc` from {name} -->",
             "| Test | Bound (asserted) | Measured |", "|---|---|---|",
             "| Step by step, the same input stream (the sensor stream of a float closed-loop "
             "fig3/fig4 run replayed into both backends, stand phase included): max over all "
             "cycles and both wheels of \\|C_fixed − C_float\\| | ≤ 0.05 N·m; fault bits "
             f"identical; \\|Δθ̂_p\\| ≤ 10⁻⁵ rad | {f3['step_max_torque_diff_nm']:.3f} N·m (fig3, "
             f"{f3['cycles']} cycles), {f4['step_max_torque_diff_nm']:.3f} N·m (fig4, "
             f"{f4['cycles']} cycles); Δθ̂_p ≤ "
             f"{sci(max(f3['step_max_pitch_diff_rad'], f4['step_max_pitch_diff_rad']))} rad |",
             "| Closed loop (each backend drives its own simulation), wheel torque averaged over "
             "50 ms (25 cycles, what the drive follows): RMS / max of the difference | ≤ 0.6 N·m "
             f"/ ≤ 3 N·m | {f3['closed_avg_rms_nm']:.2f} / {f3['closed_avg_max_nm']:.2f} N·m "
             f"(fig3), {f4['closed_avg_rms_nm']:.2f} / {f4['closed_avg_max_nm']:.2f} N·m (fig4) |",
             "| Closed loop, per cycle: RMS of the difference, against the float loop's own "
             "sensitivity (float vs float with the wheel radius changed by 1 ppm) | ≤ 1.5 × the "
             f"sensitivity | {f3['closed_cycle_rms_nm']:.2f} vs "
             f"{f3['float_sensitivity_rms_nm']:.2f} N·m (fig3), "
             f"{f4['closed_cycle_rms_nm']:.2f} vs {f4['float_sensitivity_rms_nm']:.2f} N·m "
             "(fig4) |",
             "| Metrics | same `balanced`; every issue-4 target the float run meets, the fixed run "
             "meets; max pitch within 0.5° | table below |",
             "", "(worst wheel of each; the figures are the scenario's shipped seed, fwnn.) "
             f"Measured with {source(name, doc)}."]
    return "\n".join(lines)


def _mean_se(xs: Sequence[float]) -> tuple[float, float]:
    return statistics.mean(xs), statistics.stdev(xs) / math.sqrt(len(xs))


def paired(doc: dict[str, Any], scenario: str, case: str, key: str = "speed_rms_err_m_s"
           ) -> list[float]:
    """fwnn − fbfn of a metric over the seeds, paired by seed."""
    by = {(r["controller"], r["seed"]): r[key]
          for r in _pick(doc["runs"], scenario=scenario, case=case)}
    return [by[("fwnn", s)] - by[("fbfn", s)] for s in sorted({s for _, s in by})]


def _signed(x: float, digits: int = 2) -> str:
    """+0.25 or −0.08 (a real minus sign)."""
    return f"{x:+.{digits}f}".replace("-", "−")


def _seed_range(rs: Sequence[dict[str, Any]]) -> str:
    seeds = sorted(r["seed"] for r in rs)
    return f"{seeds[0]}–{seeds[-1]}"


def seeds_summary(name: str, doc: dict[str, Any]) -> str:
    runs = doc["runs"]
    lines = [f"<!-- generated by `python tools/control_doc.py doc` from {name} -->",
             "Over noise seeds, per scenario, case and controller: the range over the runs "
             "(speed RMS: range and mean) and the runs that miss a target.", "",
             "| scenario | case | controller | seeds | max \\|θ_p\\| ° | speed settle s | "
             "speed RMS mm/s (mean) | yaw settle s | runs missing a target |",
             "|" + "---|" * 9]
    for scenario in ("fig3", "fig4"):
        for case in CASES:
            for c in CONTROLLERS:
                rs = _pick(runs, scenario=scenario, case=case, controller=c)
                if not rs:
                    continue
                miss = sum(1 for r in rs if misses(r))
                pitch = [r["max_abs_pitch_deg"] for r in rs]
                rms = [r["speed_rms_err_m_s"] * 1e3 for r in rs]
                if scenario == "fig3":
                    settle = [r["speed_settle_s_max"] for r in rs]
                    settle_text, yaw_text = f"{min(settle):.3f}–{max(settle):.3f}", "—"
                else:
                    yaw = [r["yaw_settle_s"] for r in rs]
                    settle_text, yaw_text = "—", f"{min(yaw):.3f}–{max(yaw):.3f}"
                lines.append(f"| {scenario} | {CASE_TEXT[case]} | {c} | {_seed_range(rs)} | "
                             f"{min(pitch):.3f}–{max(pitch):.3f} | {settle_text} | "
                             f"{min(rms):.2f}–{max(rms):.2f} ({statistics.mean(rms):.2f}) | "
                             f"{yaw_text} | {miss} of {len(rs)} |")
    lines += ["", "The paired difference of the speed RMS, fwnn − fbfn (mean ± standard error "
              "over the seeds; tests/test_fwnn_vs_fbfn.py bounds mean + 2·SE ≤ 0.5 mm/s):", "",
              "| scenario | " + " | ".join(CASE_TEXT[c] for c in CASES) + " | mean + 2·SE |",
              "|---|---|---|---|---|"]
    worst: tuple[float, str, str, float] | None = None
    for scenario in ("fig3", "fig4"):
        cells, bounds = [], []
        for case in CASES:
            mean, se = _mean_se(paired(doc, scenario, case))
            cells.append(f"{_signed(mean * 1e3)} ± {se * 1e3:.2f} mm/s")
            bounds.append((mean + 2 * se) * 1e3)
            if worst is None or mean > worst[0]:
                worst = (mean, scenario, case, se)
        lines.append(f"| {scenario} | " + " | ".join(cells) +
                     f" | {min(bounds):.2f}–{max(bounds):.2f} mm/s |")
    assert worst is not None
    mean, scenario, case, se = worst
    avg = {c: statistics.mean(r["speed_rms_err_m_s"] * 1e3 for r in _pick(
        runs, scenario=scenario, case=case, controller=c)) for c in ("fwnn", "fbfn")}
    few = [(sc, case, _mean_se(paired(doc, sc, case)[:12])) for sc in ("fig3", "fig4")
           for case in CASES]
    failed = [f"{sc} {CASE_TEXT[case]} ({(m + 2 * e) * 1e3:.2f} mm/s)"
              for sc, case, (m, e) in few if (m + 2 * e) * 1e3 > 0.5]
    lines += ["", "Over seeds 1–12 alone, mean + 2·SE is "
              f"{min((m + 2 * e) * 1e3 for _, _, (m, e) in few):.2f}–"
              f"{max((m + 2 * e) * 1e3 for _, _, (m, e) in few):.2f} mm/s and the bound fails in "
              f"{len(failed)} of {len(few)} cases" + (": " + ", ".join(failed) if failed else "")
              + "."]
    lines += ["", f"The largest difference: {scenario} {CASE_TEXT[case]}, "
              f"{_signed(mean * 1e3)} ± {se * 1e3:.2f} mm/s ({mean / se:.1f} standard errors; mean "
              f"RMS fwnn {avg['fwnn']:.2f}, fbfn {avg['fbfn']:.2f} mm/s, "
              f"{_signed(100 * (avg['fwnn'] / avg['fbfn'] - 1), 1)} %).",
              "", f"Measured with {source(name, doc)}."]
    return "\n".join(lines)


def designs_table(name: str, doc: dict[str, Any]) -> str:
    runs = doc["runs"]
    lines = [f"<!-- generated by `python tools/control_doc.py doc` from {name} -->",
             "| design | max \\|θ_p\\| ° | runs > 10° | speed settle s | runs > 3 s |",
             "|---|---|---|---|---|"]
    for d, (label, _) in enumerate(DESIGNS):
        pitch, over, settle, late = [], [], [], []
        for case in CASES:
            rs = _pick(runs, design=d, case=case)
            p = [r["max_abs_pitch_deg"] for r in rs]
            s = [r["speed_settle_s_max"] or math.inf for r in rs]
            pitch.append(f"{max(p):.3f}")
            over.append(str(sum(1 for x in p if x > 10.0)))
            settle.append(f"{max(s):.3f}")
            late.append(str(sum(1 for x in s if x > 3.0)))
        lines.append(f"| {label} | {' / '.join(pitch)} | {' / '.join(over)} | "
                     f"{' / '.join(settle)} | {' / '.join(late)} |")
    overrides = "; ".join(f"{label.strip('*')}: " + (", ".join(f"{k} = {v:g}"
                          for k, v in o.items()) or "the defaults") for label, o in DESIGNS)
    lines += ["", f"(fig3 fwnn, noise seeds {min(DESIGN_SEEDS)}–{max(DESIGN_SEEDS)}, worst of "
              f"{len(DESIGN_SEEDS)} per case nominal / +40 kg / b = 0.05; the ControlConfig "
              f"overrides of each row: {overrides}.) Measured with {source(name, doc)}."]
    return "\n".join(lines)


def spec_bests(rows: Sequence[dict[str, Any]]) -> list[tuple[tuple[float, float, float],
                                                             dict[str, Any] | None,
                                                             dict[str, Any] | None]]:
    """For each specification of the sweep, the best point of the FWNN and of the FBFN."""
    import itertools

    from etwrv.sweeps.yaw_gain import OVERSHOOT_RAD, PEAK_RATE_RAD_S, TORQUE_NM, best_under

    return [(spec, best_under(rows, "fwnn", *spec), best_under(rows, "fbfn", *spec))
            for spec in itertools.product(OVERSHOOT_RAD, PEAK_RATE_RAD_S, TORQUE_NM)]


def _point(rows: Sequence[dict[str, Any]], controller: str, ky: float, lim: float = 1.8,
           k2: float = 40.0) -> dict[str, Any]:
    return next(r for r in rows if r["controller"] == controller and r["ky"] == ky
                and r["rate_limit_rad_s"] == lim and r["k2_nm_s_rad"] == k2)


def _gains(r: dict[str, Any]) -> str:
    return f"K_y = {r['ky']:g}, ω_lim = {r['rate_limit_rad_s']:g}, k2 = {r['k2_nm_s_rad']:g}"


def yawsweep_summary(name: str, doc: dict[str, Any]) -> str:
    rows = doc["rows"]
    bests = spec_bests(rows)
    wins = [b for b in bests if b[2] is None or (b[1] is not None and
                                                  b[1]["settle_s"] <= b[2]["settle_s"])]
    losses = [b for b in bests if b not in wins]
    lines = [f"<!-- generated by `python tools/control_doc.py doc` from {name} -->",
             f"- The FWNN is no slower in {len(wins)} of the {len(bests)} specifications."]
    if losses:
        lines.append("- The FBFN is faster in " + "; ".join(
            f"overshoot ≤ {s[0] * 1e3:g} mrad, peak rate ≤ {s[1]:g} rad/s, "
            f"{'saturation allowed' if s[2] >= 50.0 else 'no saturation'}: "
            f"{g['settle_s']:.3f} vs {f['settle_s']:.3f} s" for s, f, g in losses
            if f is not None and g is not None) + ".")
    s0, f0, g0 = bests[0]
    lines.append(f"- Strictest specification ({s0[0] * 1e3:g} mrad, {s0[1]:g} rad/s, no "
                 "saturation): the FWNN reaches "
                 + (f"{f0['settle_s']:.3f} s at {_gains(f0)}" if f0 else "no point")
                 + "; the FBFN " + (f"{g0['settle_s']:.3f} s at {_gains(g0)}" if g0 else
                                    "no point") + ".")
    for ky in (5.0, 6.0, 7.0):
        f, g = _point(rows, "fwnn", ky), _point(rows, "fbfn", ky)
        lines.append(f"- K_y = {ky:g}, ω_lim = 1.8, k2 = 40 (worst of the three cases): FWNN "
                     f"{f['settle_s']:.3f} s, overshoot {f['overshoot_rad'] * 1e3:.1f} mrad, peak "
                     f"rate {f['peak_rate_rad_s']:.2f} rad/s; FBFN {g['settle_s']:.3f} s, "
                     f"{g['overshoot_rad'] * 1e3:.1f} mrad, {g['peak_rate_rad_s']:.2f} rad/s.")
    wall = doc.get("wall_time_s")
    lines += ["", f"Measured with {source(name, doc)}"
              + (f"; {wall / 60:.1f} min wall time." if wall else ".")]
    return "\n".join(lines)


SECTIONS: dict[str, tuple[str, str, Callable[[str, dict[str, Any]], str]]] = {
    # section name: (page, group, renderer)
    "results": ("control", "results", results_table),
    "seeds": ("control", "seeds", seeds_summary),
    "designs": ("control", "designs", designs_table),
    "yawsweep": ("control", "yawsweep", yawsweep_summary),
    "fixed-tracking": ("fixed", "results", tracking_table),
    "fixed-metrics": ("fixed", "results", fixed_table),
}


def markers(section: str) -> tuple[str, str]:
    return f"<!-- control:{section} -->", f"<!-- /control:{section} -->"


def render(section: str, data: Path = DATA) -> str:
    _, group, renderer = SECTIONS[section]
    return renderer(*newest(group, data))


def splice(page: str, section: str, body: str) -> str:
    begin, end = markers(section)
    head, sep, rest = page.partition(begin)
    _, sep2, tail = rest.partition(end)
    if not sep or not sep2:
        raise ValueError(f"the page has no {begin} … {end} markers")
    return f"{head}{begin}\n{body}\n{end}{tail}"


def pages(data: Path = DATA) -> dict[str, str]:
    """Every page with its sections rendered from the committed runs."""
    out = {key: path.read_text(encoding="utf-8") for key, path in PAGES.items()}
    for section, (page, _, _) in SECTIONS.items():
        if markers(section)[0] in out[page]:
            out[page] = splice(out[page], section, render(section, data))
    return out


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python tools/control_doc.py", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = parser.add_subparsers(dest="cmd", required=True)
    rec = sub.add_parser("record", help="run a group of closed loops and commit them")
    rec.add_argument("group", choices=GROUPS)
    rec.add_argument("--jobs", type=int, default=2, help="worker processes (default 2)")
    sub.add_parser("doc", help="re-render the marked sections of the pages")
    sub.add_parser("check", help="exit 1 when a page differs from what is rendered")
    args = parser.parse_args(argv)
    if args.cmd == "record":
        if args.jobs < 1:
            parser.error("--jobs: must be at least 1")
        print(record(args.group, args.jobs))
        return 0
    try:
        rendered = pages()
    except (FileNotFoundError, ValueError) as exc:
        print(f"control_doc: {exc}", file=sys.stderr)
        return 2
    stale = [key for key, text in rendered.items()
             if text != PAGES[key].read_text(encoding="utf-8")]
    if args.cmd == "check":
        for key in stale:
            print(f"control_doc: {PAGES[key].relative_to(ROOT)} is stale: run "
                  "`python tools/control_doc.py doc`", file=sys.stderr)
        return 1 if stale else 0
    for key in stale:
        PAGES[key].write_text(rendered[key], encoding="utf-8")
        print(f"wrote {PAGES[key].relative_to(ROOT)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
