"""The yaw-gain sweep behind docs/control.md section 7 ("FWNN vs FBFN on yaw settle").

Runs fig4 in-process for both networks over a grid of the shared yaw-surface gains (K_y, the
turn-rate limit ω_lim, k2) and the three plant cases. Then, for each specification (yaw
overshoot, peak yaw rate, torque saturation allowed or not), it prints the best worst-case settle
each controller reaches with its own gains.

    python -m etwrv.sweeps.yaw_gain [--jobs 2] [--out rows.jsonl]

The whole grid is 168 points × 3 cases × 2 controllers (its wall time: docs/control.md, with
the committed run).
"""

from __future__ import annotations

import argparse
import dataclasses
import itertools
import json
import sys
from collections.abc import Iterable, Sequence
from concurrent.futures import ProcessPoolExecutor
from typing import Any

import numpy as np

from etwrv.analysis.metrics import compute_metrics
from etwrv.runners.controlconfig import default_control_config
from etwrv.runners.inprocess import run_inprocess
from plant_emulator.scenario import load_scenario

CASES: dict[str, dict[str, float]] = {
    "nominal": {}, "load40": {"load_mass_kg": 40.0}, "friction005": {"ground_friction": 0.05}}
KY = (3.0, 4.0, 4.5, 5.0, 5.5, 6.0, 6.5, 7.0, 7.5, 8.0, 9.0, 10.0, 12.0, 14.0)
RATE_LIMIT_RAD_S = (1.6, 1.8, 2.0, 2.2)
K2_NM_S_RAD = (30.0, 40.0, 50.0)
OVERSHOOT_RAD = (0.005, 0.0075, 0.010, 0.015, 0.020)
PEAK_RATE_RAD_S = (2.2, 2.3, 2.5, 2.8)
TORQUE_NM = (49.9, 50.0)  # below the limit, or saturation allowed


def run_point(controller: str, ky: float, rate_limit_rad_s: float, k2_nm_s_rad: float
              ) -> dict[str, Any]:
    """fig4 in the three cases at one grid point: the worst case of each figure."""
    settle, over, rate, torque = [], [], [], []
    for overrides in CASES.values():
        sc = load_scenario("fig4")
        if overrides:
            sc = sc.with_plant(**overrides)
        cfg = dataclasses.replace(default_control_config(sc, controller), ky=ky,
                                  yaw_rate_limit_rad_s=rate_limit_rad_s, k2_nm_s_rad=k2_nm_s_rad)
        result = run_inprocess(sc, controller, config=cfg)
        m = compute_metrics(result.trace, sc, "inprocess", controller, faults=result.faults)
        if not m["balanced"] or m["yaw_settle_s"] is None:
            settle.append(float("inf"))
        else:
            settle.append(float(m["yaw_settle_s"]))
        yaw_err = np.asarray(result.trace["yaw_err_rad"])  # starts at +π/4
        over.append(float(max(0.0, -yaw_err.min())))
        rate.append(float(np.abs(np.asarray(result.trace["yaw_rate_rad_s"])).max()))
        torque.append(float(m["max_abs_torque_nm"]))
    return {"controller": controller, "ky": ky, "rate_limit_rad_s": rate_limit_rad_s,
            "k2_nm_s_rad": k2_nm_s_rad, "settle_s": max(settle), "overshoot_rad": max(over),
            "peak_rate_rad_s": max(rate), "max_torque_nm": max(torque)}


def best_under(rows: Iterable[dict[str, Any]], controller: str, overshoot_rad: float,
               peak_rate_rad_s: float, torque_nm: float) -> dict[str, Any] | None:
    """The row of `controller` with the shortest settle within the specification, or None."""
    ok = [r for r in rows if r["controller"] == controller and r["overshoot_rad"] <= overshoot_rad
          and r["peak_rate_rad_s"] <= peak_rate_rad_s and r["max_torque_nm"] <= torque_nm]
    return min(ok, key=lambda r: r["settle_s"]) if ok else None


def _point(args: tuple[str, float, float, float]) -> dict[str, Any]:
    return run_point(*args)


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m etwrv.sweeps.yaw_gain", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--jobs", type=int, default=1, help="worker processes (default 1)")
    parser.add_argument("--out", help="also write every grid row to this JSON-lines file")
    args = parser.parse_args(argv)
    grid = [(c, ky, lim, k2) for c in ("fwnn", "fbfn")
            for ky, lim, k2 in itertools.product(KY, RATE_LIMIT_RAD_S, K2_NM_S_RAD)]
    with ProcessPoolExecutor(max_workers=max(1, args.jobs)) as pool:
        rows = list(pool.map(_point, grid))
    if args.out:
        with open(args.out, "w", encoding="utf-8") as fh:
            for row in rows:
                fh.write(json.dumps(row) + "\n")
    fwnn_wins = total = 0
    print("overshoot_mrad peak_rate_rad_s torque_nm | fwnn s (K_y, ω_lim, k2) | fbfn s (...)")
    for spec in itertools.product(OVERSHOOT_RAD, PEAK_RATE_RAD_S, TORQUE_NM):
        best = {c: best_under(rows, c, *spec) for c in ("fwnn", "fbfn")}
        cells = []
        for c in ("fwnn", "fbfn"):
            b = best[c]
            cells.append("none" if b is None else
                         f"{b['settle_s']:.3f} ({b['ky']:g}, {b['rate_limit_rad_s']:g}, "
                         f"{b['k2_nm_s_rad']:g})")
        f, g = best["fwnn"], best["fbfn"]
        if f is not None or g is not None:
            total += 1
            if g is None or (f is not None and f["settle_s"] <= g["settle_s"]):
                fwnn_wins += 1
        print(f"{spec[0] * 1e3:5.1f} {spec[1]:4.1f} {spec[2]:5.1f} | {cells[0]} | {cells[1]}")
    print(f"fwnn no slower in {fwnn_wins} of {total} specifications")
    return 0


if __name__ == "__main__":
    sys.exit(main())
