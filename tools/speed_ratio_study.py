#!/usr/bin/env python3
"""The speed-RMS bar under IMU loss and jitter, over several noise seeds, and why it moves.

    python tools/speed_ratio_study.py record [--seeds 3-10] [--jobs 2]   # about 1.5 min, 2 cores
    python tools/speed_ratio_study.py render                              # the table of safety.md
    python tools/speed_ratio_study.py residual [--seeds 3-10]             # what θ_acc's error is

The campaign judges issue 16's bar (speed RMS within 1.5x of no fault) on one run of each
fault case against the mean of its no-fault case on six noise seeds: a small error (a few
mm/s) whose one run is one draw. This study runs the campaign's
loss and jitter cases, riding and standing (etwrv/faults/default.toml: fig3's vehicle, 0.8 m/s
or standing, the fault from the onset for its duration, the RMS of the plant's speed minus the
command from the onset to the end) on the lockstep rig of the tests (tests/lockstep_rig.py:
both apps in one process, the emulator's fault injector; deterministic) for each seed (the
scenario's noise seed and the fault's draw), and reports per case:

* the ratio seed by seed (the campaign's judge) and pooled: the mean over seeds of the fault
  case's RMS against the mean of the no-fault RMS;
* the fraction of cycles the controller ran on a predicted IMU sample;
* ``pull_lf_mrad``: the low-frequency part of the tilt filter's accelerometer pull, the standard
  deviation of its 0.25 s sums (firmware_py/control/estimator.py: each cycle the pitch moves by
  gyro·dt plus k·(θ_acc − θ); the pull is that second term). It is the mechanism: θ_acc carries
  an error of tens of mrad on every sample (the chassis's real acceleration from the
  cycle-to-cycle torque noise, which the estimator's v̇, a 30 ms filtered derivative, cannot
  follow). Summed over consecutive cycles it cancels, because ∫v̇ dt telescopes to a speed
  change; on a predicted cycle the accelerometer is not used, the cancellation breaks, and
  what remains is a slow pitch error the speed loop sees as a lean.

``residual`` measures that error on the no-fault runs (standing and riding): θ_acc − θ_p
(the plant's pitch), its autocorrelation over a few cycles, its correlation with the errors of
the estimator's v̇ and ω̇_p against the plant's, and the wheel-torque sum's spread and
autocorrelation (docs/data/speed-ratio-residual.json, the second table of docs/safety.md).

``--out`` writes docs/data/speed-ratio-study.json (with the command, commit and date);
``render`` prints the markdown table docs/safety.md carries (tests/test_speed_ratio_study.py
checks the page against it).
"""

from __future__ import annotations

import argparse
import dataclasses
import datetime
import json
import subprocess
import sys
from multiprocessing import Pool
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
from lockstep_rig import run_lockstep  # the tests' rig, found by path

from etwrv.faults.matrix import Case, case_scenario, load_matrix
from plant_emulator.dynamics import PITCH_RAD

ROOT = Path(__file__).resolve().parents[1]
DATA = ROOT / "docs" / "data" / "speed-ratio-study.json"
RESIDUAL = ROOT / "docs" / "data" / "speed-ratio-residual.json"
LAGS = 8  # cycles of autocorrelation reported
BLOCK_S = 0.25
# (label, matrix case, extra fault parameters): the campaign's riding loss and jitter cases,
# and the loss cases again with whole samples dropped (the bar's wording: "20 % of IMU
# samples"; a frame dropped with probability p loses the sample with 1 - (1 - p)^3).
# The first row of each riding is its no-fault baseline (the scenario of a loss case, no fault).
CASES: tuple[tuple[str, str, str], ...] = (
    ("no fault", "loss-imu-20pct-riding", ""),
    ("loss 5 % of frames", "loss-imu-5pct-riding", ""),
    ("loss 20 % of frames", "loss-imu-20pct-riding", ""),
    ("loss 5 % of samples", "loss-imu-5pct-riding", "per=sample"),
    ("loss 20 % of samples", "loss-imu-20pct-riding", "per=sample"),
    ("jitter 1 ms", "jitter-imu-1ms-riding", ""),
    ("jitter 3 ms", "jitter-imu-3ms-riding", ""),
    ("standing: no fault", "loss-imu-20pct-standing", ""),
    ("standing: loss 5 % of frames", "loss-imu-5pct-standing", ""),
    ("standing: loss 20 % of frames", "loss-imu-20pct-standing", ""),
    ("standing: loss 20 % of samples", "loss-imu-20pct-standing", "per=sample"),
    ("standing: jitter 3 ms", "jitter-imu-3ms-standing", ""),
)


def is_baseline(label: str) -> bool:
    """The no-fault row of its riding."""
    return label.endswith("no fault")


def _case(name: str) -> Case:
    for case in load_matrix():
        if case.name == name:
            return case
    raise SystemExit(f"speed_ratio_study: no case {name!r} in the shipped matrix; "
                     "fix CASES to name one of etwrv/faults/default.toml's")


def fault_text(case: Case, extra: str, seed: int) -> str:
    """The case's one fault as an ``--fault`` text, with the extra parameters and the seed."""
    (spec,) = case.faults
    text = (f"{spec.kind}:target={spec.target},start_s={spec.start_s},"
            f"duration_s={spec.duration_s},magnitude={spec.magnitude},seed={seed}")
    if spec.duration_s is None:
        raise SystemExit(f"speed_ratio_study: case {case.name} has a permanent fault; "
                         "the study needs a fault window")
    return f"{text},{extra}" if extra else text


def measure(job: tuple[str, str, str, int]) -> dict[str, float]:
    """One run: the speed RMS error from the onset to the end, the predicted fraction and the
    low-frequency pull, for one case and seed."""
    label, name, extra, seed = job
    case = _case(name)
    scenario = case_scenario(case)
    scenario = dataclasses.replace(scenario, seed=seed)
    rows: list[tuple[float, bool, float, float]] = []

    def on_cycle(emu, ctrl) -> None:  # type: ignore[no-untyped-def]
        rows.append((emu.sim.t_s, ctrl.hw.imu_new, ctrl.step.estimator.pitch_rad,
                     ctrl.meas.gyro_y_rad_s))

    faults = () if is_baseline(label) else (fault_text(case, extra, seed),)
    run = run_lockstep(faults=faults, duration_s=scenario.duration_s, scenario=scenario,
                       on_cycle=on_cycle)
    onset = case.onset_s
    w = run.t_s >= onset
    err = run.speed_m_s[w] - (case.riding_speed_m_s if case.riding else 0.0)
    a = np.array(rows, dtype=float)
    dt = 1.0 / scenario.control_rate_hz
    pull = np.diff(a[:, 2]) - a[1:, 3] * dt
    t = a[1:, 0]
    window_s = case.faults[0].duration_s or 0.0
    sel = (t >= onset) & (t < onset + window_s)
    blocks = np.add.reduceat(pull[sel], np.arange(0, int(sel.sum()), round(BLOCK_S / dt)))
    return {"speed_rms_mm_s": float(np.sqrt(np.mean(err ** 2)) * 1e3),
            "predicted_fraction": float(1.0 - np.mean(a[1:, 1][sel])),
            "pull_lf_mrad": float(np.std(blocks) * 1e3)}


def _recorded(sub: str, seeds: list[int], jobs: int, rows: list) -> dict[str, object]:
    """A recording with what made it: the command, the commit, the date (UTC)."""
    commit = subprocess.run(["git", "-C", str(ROOT), "rev-parse", "--short", "HEAD"],
                            capture_output=True, text=True).stdout.strip()
    return {"command": f"python tools/speed_ratio_study.py {sub} --seeds "
                       f"{seeds[0]}-{seeds[-1]} --jobs {jobs}",
            "commit": commit, "date": datetime.datetime.now(datetime.UTC)
            .strftime("%Y-%m-%dT%H%MZ"), "seeds": seeds, "rows": rows}


def _autocorr(x: np.ndarray, lags: int) -> list[float]:
    x = x - x.mean()
    return [float(np.dot(x[:-k], x[k:]) / np.dot(x, x)) for k in range(1, lags + 1)]


def measure_residual(job: tuple[str, int, bool]) -> dict[str, object]:
    """One no-fault run: θ_acc's error against the plant and what it follows (``ideal``: the
    scenario's IMU without noise and bias)."""
    name, seed, ideal = job
    case = _case(name)
    scenario = dataclasses.replace(case_scenario(case), seed=seed)
    if ideal:
        scenario = dataclasses.replace(
            scenario, sensors=dataclasses.replace(scenario.sensors, noise=False))
    rows: list[tuple[float, ...]] = []

    def on_cycle(emu, ctrl) -> None:  # type: ignore[no-untyped-def]
        # After the cycle, before its torque frames reach the plant: the plant's accelerations
        # under the torque the sample was measured with.
        est = ctrl.step.estimator
        st = emu.sim.vehicle.state
        v_dot, w_dot, _ = emu.sim.vehicle.accelerations()
        rows.append((emu.sim.t_s, est.accel_tilt_rad - st[PITCH_RAD],
                     est.accel_m_s2 - v_dot, est.pitch_acc_rad_s2 - w_dot,
                     ctrl.out.torque_left_nm + ctrl.out.torque_right_nm))

    run_lockstep(duration_s=scenario.duration_s, scenario=scenario, on_cycle=on_cycle)
    a = np.array(rows, dtype=float)
    a = a[a[:, 0] >= case.onset_s]
    err, v_err, w_err, torque = a[:, 1], a[:, 2], a[:, 3], a[:, 4]
    return {"residual_std_mrad": float(err.std() * 1e3),
            "residual_autocorr": _autocorr(err, LAGS),
            "corr_accel_error": float(np.corrcoef(err, v_err)[0, 1]),
            "corr_pitch_accel_error": float(np.corrcoef(err, w_err)[0, 1]),
            "accel_error_std_m_s2": float(v_err.std()),
            "torque_sum_std_nm": float(torque.std()),
            "torque_autocorr": _autocorr(torque, LAGS)}


def record_residual(seeds: list[int], jobs: int) -> dict[str, object]:
    names = (("riding", "loss-imu-20pct-riding", False),
             ("standing", "loss-imu-20pct-standing", False),
             ("standing, ideal IMU", "loss-imu-20pct-standing", True))
    jobs_list = [(name, seed, ideal) for _, name, ideal in names for seed in seeds]
    with Pool(jobs) as pool:
        results = pool.map(measure_residual, jobs_list)
    rows = []
    for label, name, ideal in names:
        mine = [r for (n, _, i), r in zip(jobs_list, results, strict=True)
                if n == name and i == ideal]
        row: dict[str, object] = {"case": f"{label}: no fault"}
        for key in mine[0]:
            values = np.array([r[key] for r in mine], dtype=float)
            row[key] = values.mean(axis=0).tolist() if values.ndim > 1 else float(values.mean())
        row["residual_std_mrad_by_seed"] = [r["residual_std_mrad"] for r in mine]
        rows.append(row)
    return _recorded("residual", seeds, jobs, rows)


def render_residual(data: dict) -> str:
    """The residual table of docs/safety.md."""
    seeds = data["seeds"]
    lags = ", ".join(str(k) for k in range(1, LAGS + 1))
    lines = [f"Measured by `{data['command']}` at {data['commit']} on {data['date']} "
             f"(no fault, seeds {seeds[0]}-{seeds[-1]}, means over seeds; lockstep, 500 Hz):",
             "",
             "| run | θ_acc − θ_p, std | its autocorrelation, lags "
             f"{lags} cycles | correlation with the v̇ error / the ω̇_p error "
             f"| v̇ error, std | torque sum, std | its autocorrelation, lags {lags} |",
             "|---|---|---|---|---|---|---|"]
    for r in data["rows"]:
        ac = " ".join(f"{x:+.2f}" for x in r["residual_autocorr"])
        tac = " ".join(f"{x:+.2f}" for x in r["torque_autocorr"])
        lines.append(
            f"| {r['case']} | {r['residual_std_mrad']:.1f} mrad | {ac} "
            f"| {r['corr_accel_error']:+.3f} / {r['corr_pitch_accel_error']:+.3f} "
            f"| {r['accel_error_std_m_s2']:.2f} m/s² | {r['torque_sum_std_nm']:.2f} N·m "
            f"| {tac} |")
    return "\n".join(lines) + "\n"


def record(seeds: list[int], jobs: int) -> dict[str, object]:
    jobs_list = [(label, name, extra, seed) for label, name, extra in CASES for seed in seeds]
    with Pool(jobs) as pool:
        results = pool.map(measure, jobs_list)
    by_case: dict[str, list[dict[str, float]]] = {}
    for (label, *_), res in zip(jobs_list, results, strict=True):
        by_case.setdefault(label, []).append(res)
    rows = []
    base: list[float] = []
    for label, _name, _extra in CASES:
        rms = [r["speed_rms_mm_s"] for r in by_case[label]]
        if is_baseline(label):
            base = rms
        ratios = [f / b for f, b in zip(rms, base, strict=True)]
        rows.append({
            "case": label, "speed_rms_mm_s": rms, "ratio_by_seed": ratios,
            "pooled_ratio": float(np.mean(rms) / np.mean(base)),
            "seeds_over_1_5": sum(r > 1.5 for r in ratios),
            "predicted_fraction": float(np.mean([r["predicted_fraction"]
                                                 for r in by_case[label]])),
            "pull_lf_mrad": float(np.mean([r["pull_lf_mrad"] for r in by_case[label]])),
        })
    return _recorded("record", seeds, jobs, rows)


def render(data: dict) -> str:
    """The markdown table of docs/safety.md for a recorded study."""
    seeds = data["seeds"]
    lines = [f"Measured by `{data['command']}` at {data['commit']} on {data['date']} "
             f"(seeds {seeds[0]}-{seeds[-1]}, lockstep; riding at 0.8 m/s unless standing):",
             "",
             "| case | speed RMS error, mean over seeds | pooled ratio | ratio by seed "
             "| seeds over 1.5× | predicted cycles | LF pull (std of 0.25 s sums) |",
             "|---|---|---|---|---|---|---|"]
    for r in data["rows"]:
        rms = r["speed_rms_mm_s"]
        rat = r["ratio_by_seed"]
        lines.append(
            f"| {r['case']} | {np.mean(rms):.2f} mm/s ({min(rms):.2f}-{max(rms):.2f}) "
            f"| {r['pooled_ratio']:.2f}× | {min(rat):.2f}-{max(rat):.2f}× "
            f"| {r['seeds_over_1_5']} of {len(rat)} | {100 * r['predicted_fraction']:.0f} % "
            f"| {r['pull_lf_mrad']:.3f} mrad |")
    return "\n".join(lines) + "\n"


def _seeds(text: str) -> list[int]:
    try:
        lo, _, hi = text.partition("-")
        seeds = list(range(int(lo), int(hi or lo) + 1))
    except ValueError:
        seeds = []
    if not seeds or seeds[0] < 0:
        raise argparse.ArgumentTypeError(f"--seeds: want FIRST-LAST, e.g. 3-10 (got {text!r})")
    return seeds


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = p.add_subparsers(dest="cmd", required=True)
    rec = sub.add_parser("record", help="run the study and write --out")
    rec.add_argument("--seeds", type=_seeds, default=_seeds("3-10"))
    rec.add_argument("--jobs", type=int, default=2)
    rec.add_argument("--out", type=Path, default=DATA)
    sub.add_parser("render", help="print the table of the committed study")
    res = sub.add_parser("residual", help="measure θ_acc's error (no fault) and write --out")
    res.add_argument("--seeds", type=_seeds, default=_seeds("3-10"))
    res.add_argument("--jobs", type=int, default=2)
    res.add_argument("--out", type=Path, default=RESIDUAL)
    sub.add_parser("render-residual", help="print the residual table of the committed data")
    args = p.parse_args(argv)
    if args.cmd == "record":
        data = record(args.seeds, max(1, args.jobs))
        args.out.write_text(json.dumps(data, indent=1) + "\n")
        print(render(data), end="")
        return 0
    if args.cmd == "residual":
        data = record_residual(args.seeds, max(1, args.jobs))
        args.out.write_text(json.dumps(data, indent=1) + "\n")
        print(render_residual(data), end="")
        return 0
    if args.cmd == "render-residual":
        print(render_residual(json.loads(RESIDUAL.read_text())), end="")
        return 0
    print(render(json.loads(DATA.read_text())), end="")
    return 0


if __name__ == "__main__":
    sys.exit(main())
