"""`etwrv linearize [--load-kg KG] [--load-height-m H] [--json]`: reduced-model coefficients.

Prints the linearisation at upright of the nonlinear plant (plant_emulator.linearize) for the
Table I vehicle, optionally with an extra point load. With --json the last stdout line is one
JSON object {"A22": …, "A23": …, "A43": …, "A66": …, "B2": …, "B4": …, "B6": …, …,
"convention": "…"} in SI units.
"""

from __future__ import annotations

import argparse
import json
from typing import Any

from etwrv_can.cliargs import nonnegative_float
from plant_emulator.linearize import CONVENTION, linearize
from plant_emulator.params import VehicleParams

PAPER_KEYS = ("A22", "A23", "A43", "A66", "B2", "B4", "B6")


def add_subparser(subparsers: Any) -> None:
    """Register `linearize`."""
    p = subparsers.add_parser(
        "linearize", help="coefficients A22…B6 of the reduced model at upright",
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    p.add_argument("--load-kg", type=nonnegative_float, default=0.0, help="extra point load [kg]")
    p.add_argument(
        "--load-height-m",
        type=float,
        default=None,
        help="height of the load above the axle [m]; None: at the chassis CG",
    )
    p.add_argument("--json", action="store_true", help="last stdout line = one JSON object")
    p.set_defaults(func=main)


def coefficients(load_kg: float = 0.0, load_height_m: float | None = None) -> dict[str, Any]:
    """The paper's seven coefficients first, then the rest, and the sign convention."""
    params = VehicleParams().with_load(load_kg, load_height_m)
    lin = linearize(params).as_dict()
    out: dict[str, Any] = {k: lin[k] for k in PAPER_KEYS}
    out.update({k: v for k, v in lin.items() if k not in out})
    out["convention"] = CONVENTION
    return out


def main(args: argparse.Namespace) -> int:
    """Entry point of `etwrv linearize` (ValueError from bad parameters → exit code 2)."""
    out = coefficients(args.load_kg, args.load_height_m)
    if args.json:
        print(json.dumps(out, allow_nan=False))
        return 0
    where = "at the chassis CG" if args.load_height_m is None else f"at {args.load_height_m} m"
    print(f"Table I vehicle, extra load {args.load_kg} kg {where}")
    for key, value in out.items():
        if key != "convention":
            print(f"  {key:4s} = {value: .6g}")
    print(f"  ({out['convention']})")
    return 0
