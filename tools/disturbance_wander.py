#!/usr/bin/env python3
"""How imperfect IMU timing moves the disturbance the predictor learns, and what that costs
when the encoders are then lost for good.

    python tools/disturbance_wander.py [--seeds 1-6]

On the lockstep rig of the tests (tests/lockstep_rig.py: both apps in one process, the
emulator's fault injector; deterministic), fig3 riding at 0.8 m/s, the IMU fault from 0.5 s:
3 ms jitter, 20 % of the samples lost, 5 % of the frames lost, each on every seed (the fault's
draw), and once with no fault. Per run: the predictor's learnt d_v at 3.0 s and its standard
deviation over 1.5-3.0 s (a 3 s run), then, in a 13 s run with the encoders also lost at 3.0 s,
the largest |true speed| from the stop to SAFE (the hold; the bound of docs/safety.md is 0.10
m/s). Run it on another commit with that commit's tree first on PYTHONPATH. A measurement,
not a test; docs/data/disturbance-wander-*.txt holds its output.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
from lockstep_rig import run_lockstep  # the tests' rig, found by path

from firmware_py.safety import LifeState

FAULTS = {
    "3 ms jitter": "jitter:target=imu,start_s=0.5,duration_s=20,magnitude=3,seed={seed}",
    "20 % of samples lost": "loss:target=imu,start_s=0.5,duration_s=20,magnitude=20,"
                            "per=sample,seed={seed}",
    "5 % of frames lost": "loss:target=imu,start_s=0.5,duration_s=20,magnitude=5,seed={seed}",
}
ENCODERS_LOST = "gap:target=encoders,start_s=3.0"


def learnt(faults: tuple[str, ...]) -> tuple[float, float]:
    """(d_v at 3.0 s, its standard deviation over 1.5-3.0 s) [m/s²]."""
    seen: list[float] = []

    def observe(emu, ctrl) -> None:  # type: ignore[no-untyped-def]
        if emu.sim.t_s >= 1.5:
            seen.append(float(ctrl.predictor.dist_speed_m_s2))

    run_lockstep(faults=faults, duration_s=3.0, on_cycle=observe)
    return seen[-1], float(np.std(seen))


def held_speed(faults: tuple[str, ...]) -> float:
    """The largest |true speed| while held, the encoders lost at 3.0 s [m/s]."""
    run = run_lockstep(faults=(ENCODERS_LOST, *faults), duration_s=13.0)
    safe = run.state == LifeState.SAFE
    end = int(np.argmax(safe)) if safe.any() else len(run.t_s)
    stop_s = run.t_s[end - 1] - run.ctrl.safety.hold_s
    held = (run.t_s >= stop_s) & (np.arange(len(run.t_s)) < end)
    return float(np.max(np.abs(run.speed_m_s[held])))


def _seeds(text: str) -> list[int]:
    lo, _, hi = text.partition("-")
    return list(range(int(lo), int(hi or lo) + 1))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=_seeds, default=_seeds("1-6"))
    args = ap.parse_args()
    commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=Path.cwd(),
                            capture_output=True, text=True).stdout.strip() or "unknown"
    print(f"# python tools/disturbance_wander.py --seeds {args.seeds[0]}-{args.seeds[-1]}, "
          f"firmware from {Path(sys.modules['firmware_py'].__file__ or '').parent.parent} "
          f"(commit {commit} of the working directory)")
    d_v, std = learnt(())
    print(f"no fault: d_v at 3 s {d_v:+.3f} m/s^2, std {std:.4f}; held speed "
          f"{held_speed(()):.3f} m/s")
    for name, spec in FAULTS.items():
        for seed in args.seeds:
            fault = (spec.format(seed=seed),)
            d_v, std = learnt(fault)
            print(f"{name}, seed {seed}: d_v at 3 s {d_v:+.3f} m/s^2, std {std:.4f}; held "
                  f"speed {held_speed(fault):.3f} m/s", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
