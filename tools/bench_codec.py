#!/usr/bin/env python3
"""Print the codec benchmark: encode + decode µs per frame, ours vs cantools, same run."""

from __future__ import annotations

import argparse
import json
import platform

from etwrv_can.bench import codec_benchmark


def main() -> None:
    """Run the benchmark and print a table (or JSON with --json)."""
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("-n", type=int, default=5000, help="calls per timing run")
    parser.add_argument("--repeats", type=int, default=7, help="runs; the median is reported")
    parser.add_argument("--json", action="store_true", help="print JSON")
    args = parser.parse_args()
    res = codec_benchmark(args.n, args.repeats)
    if args.json:
        print(json.dumps(res, indent=2))
        return
    print(f"python {platform.python_version()}, median of {args.repeats} x {args.n} calls,"
          " µs per frame")
    print(f"{'message':30s} {'ours enc':>9s} {'ours dec':>9s} {'ct enc':>9s} {'ct dec':>9s}"
          f" {'ours e+d':>9s} {'ct e+d':>9s} {'ratio':>6s}")
    for name, r in res.items():
        if name == "mean":
            continue
        print(f"{name:30s} {r['ours_encode']:9.2f} {r['ours_decode']:9.2f} "
              f"{r['cantools_encode']:9.2f} {r['cantools_decode']:9.2f} "
              f"{r['ours_total']:9.2f} {r['cantools_total']:9.2f} {r['speedup']:6.1f}")
    m = res["mean"]
    print(f"{'mean':30s} {'':9s} {'':9s} {'':9s} {'':9s} {m['ours_total']:9.2f} "
          f"{m['cantools_total']:9.2f} {m['speedup']:6.1f}")


if __name__ == "__main__":
    main()
