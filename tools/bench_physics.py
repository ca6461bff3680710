"""Benchmark the plant physics: one simulated second at 500 Hz with 4 RK4 sub-steps.

Usage: python tools/bench_physics.py [--repeats N] [--json]
Prints the vehicle-only and the full-physics (vehicle + two drives + IMU) figures; with --json
the last line is one JSON object {"vehicle": {...}, "full": {...}}.
"""

from __future__ import annotations

import argparse
import json
import sys

from plant_emulator.bench import bench_plant


def main(argv: list[str] | None = None) -> int:
    """Run both benchmarks and print them."""
    parser = argparse.ArgumentParser(description="plant physics benchmark")
    parser.add_argument("--repeats", type=int, default=7)
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args(argv)
    vehicle = bench_plant(repeats=args.repeats, with_sensors=False)
    full = bench_plant(repeats=args.repeats, with_sensors=True)
    for name, r in (("vehicle only", vehicle), ("vehicle+drives+IMU", full)):
        print(
            f"{name:20s}: 1 s at {r['rate_hz']:.0f} Hz x {r['substeps']} RK4 sub-steps: "
            f"median {1e3 * r['wall_median_s']:.1f} ms (p10 {1e3 * r['wall_p10_s']:.1f}, "
            f"p90 {1e3 * r['wall_p90_s']:.1f}), ratio to real time {r['realtime_ratio_median']:.3f}"
        )
    if args.json:
        print(json.dumps({"vehicle": vehicle, "full": full}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
