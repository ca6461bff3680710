"""Derive the vehicle's equations of motion with sympy (Kane's method) and check the plant model.

Independent of the hand derivation in docs/physics.md: every body is placed in the world frame
from rotation matrices, angular velocities come from Ṙ·Rᵀ, the wheel spin rates from the
no-slip condition at the contact points (solved here, not assumed), and the generalized inertia
and active forces are formed from partial velocities. The result, M(q)·u̇ = F(q, u, inputs) in
the generalized speeds u = (v, ω_p, ω_y), is printed and compared numerically with
plant_emulator.dynamics.Vehicle at random states and parameter sets.

Usage:  python tools/derive_dynamics.py [--print]     (exit code 0 when the model matches)
sympy is a test-extra dependency; the runtime model never imports it.
"""

from __future__ import annotations

import argparse
import math
import random
import sys
from dataclasses import dataclass
from pathlib import Path

import sympy as sp

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from plant_emulator.dynamics import Vehicle
from plant_emulator.params import VehicleParams

SYMBOL_NAMES = "M L Ixx Iyy Izz mw Jw Jwd R D g b ba CL CR fL fR fP"


@dataclass
class Derivation:
    """Mass matrix and forcing in the speeds (v, ω_p, ω_y), with the symbols they use."""

    mass_matrix: sp.Matrix
    forcing: sp.Matrix
    symbols: dict[str, sp.Symbol]
    coords: tuple[sp.Symbol, ...]  # theta (the only coordinate that appears)
    speeds: tuple[sp.Symbol, ...]  # v, wp, wy


def _rot_y(a: sp.Expr) -> sp.Matrix:
    return sp.Matrix([[sp.cos(a), 0, sp.sin(a)], [0, 1, 0], [-sp.sin(a), 0, sp.cos(a)]])


def _rot_z(a: sp.Expr) -> sp.Matrix:
    return sp.Matrix([[sp.cos(a), -sp.sin(a), 0], [sp.sin(a), sp.cos(a), 0], [0, 0, 1]])


def _unskew(w: sp.Matrix) -> sp.Matrix:
    return sp.Matrix([w[2, 1], w[0, 2], w[1, 0]])


def derive() -> Derivation:
    """Kane's equations of the vehicle (yaw right positive, pitch forward positive)."""
    t = sp.Symbol("t")
    sym = {n: sp.Symbol(n, real=True) for n in SYMBOL_NAMES.split()}
    M, L, Ixx, Iyy, Izz = (sym[k] for k in ("M", "L", "Ixx", "Iyy", "Izz"))
    mw, Jw, Jwd, R, D, g = (sym[k] for k in ("mw", "Jw", "Jwd", "R", "D", "g"))
    b, ba = sym["b"], sym["ba"]
    X, Y, yaw, th, pl, pr = (
        sp.Function(n, real=True)(t) for n in ("X", "Y", "yaw", "th", "pl", "pr")
    )
    v, wp, wy = (sp.Function(n, real=True)(t) for n in ("v", "wp", "wy"))

    heading = _rot_z(-yaw)  # yaw positive = turning right (clockwise seen from above)
    e_f = heading * sp.Matrix([1, 0, 0])
    e_l = heading * sp.Matrix([0, 1, 0])
    e_z = sp.Matrix([0, 0, 1])
    p0 = sp.Matrix([X, Y, R])
    r_ch = heading * _rot_y(th)
    cg = p0 + L * r_ch * e_z
    wheel_c = {"L": p0 + D / 2 * e_l, "R": p0 - D / 2 * e_l}
    r_wh = {"L": heading * _rot_y(pl), "R": heading * _rot_y(pr)}

    # Kinematic relations: no side slip of the axle, speeds, and no-slip at each contact patch.
    qdot = {X.diff(t): v * e_f[0], Y.diff(t): v * e_f[1], yaw.diff(t): wy, th.diff(t): wp}
    spins = {}
    for side, sign in (("L", 1), ("R", -1)):
        w_w = _unskew(r_wh[side].diff(t) * r_wh[side].T).subs(qdot)
        v_c = wheel_c[side].diff(t).subs(qdot)
        v_contact = v_c + w_w.cross(-R * e_z)
        phid = (pl if side == "L" else pr).diff(t)
        sol = sp.solve(sp.simplify(v_contact.dot(e_f)), phid)
        spins[phid] = sp.simplify(sol[0])
        assert sp.simplify(spins[phid] - (v + sign * wy * D / 2) / R) == 0
    qdot.update(spins)

    def sub(e: sp.Matrix) -> sp.Matrix:
        return e.subs(qdot)

    bodies = [
        (M, cg, r_ch, sp.diag(Ixx, Iyy, Izz)),
        (mw, wheel_c["L"], r_wh["L"], sp.diag(Jwd, Jw, Jwd)),
        (mw, wheel_c["R"], r_wh["R"], sp.diag(Jwd, Jw, Jwd)),
    ]
    speeds_f = (v, wp, wy)
    vs, wps, wys = sp.symbols("v wp wy", real=True)
    ud = sp.symbols("vd wpd wyd", real=True)
    ths = sp.Symbol("theta", real=True)
    to_sym = {v.diff(t): ud[0], wp.diff(t): ud[1], wy.diff(t): ud[2]}

    def finish(e: sp.Expr) -> sp.Expr:
        e = e.subs(to_sym).subs({v: vs, wp: wps, wy: wys}).subs(th, ths)
        return sp.expand(e)

    kin = []
    for mass, pos, rot, inertia in bodies:
        vel = sub(pos.diff(t))
        omega = sub(_unskew(rot.diff(t) * rot.T))
        acc = sub(vel.diff(t))
        alpha = sub(omega.diff(t))
        i_w = rot * inertia * rot.T
        # Everything is invariant under a rotation about the vertical and, the wheels being
        # axisymmetric, under their spin angles: evaluate at yaw = φ_L = φ_R = 0.
        at0 = {yaw: 0, pl: 0, pr: 0}
        kin.append(tuple(x.subs(at0) if isinstance(x, sp.MatrixBase) else x
                         for x in (mass, vel, omega, acc, alpha, i_w)))  # fmt: skip

    # Active forces and torques (world vectors) on each body.
    phid_l = spins[pl.diff(t)]
    phid_r = spins[pr.diff(t)]
    t_l = sym["CL"] + sym["fL"] - b * phid_l - ba * (phid_l - wp)
    t_r = sym["CR"] + sym["fR"] - b * phid_r - ba * (phid_r - wp)
    t_chassis = -(sym["CL"] - ba * (phid_l - wp)) - (sym["CR"] - ba * (phid_r - wp)) + sym["fP"]
    loads = [
        (sp.Matrix([0, 0, -M * g]), t_chassis * e_l),
        (sp.Matrix([0, 0, -mw * g]), t_l * e_l),
        (sp.Matrix([0, 0, -mw * g]), t_r * e_l),
    ]

    rows_m = []
    rows_f = []
    for u in speeds_f:
        total = sp.Integer(0)
        for (mass, vel, omega, acc, alpha, i_w), (force, torque) in zip(kin, loads, strict=True):
            pv = vel.diff(u)
            pw = omega.diff(u)
            inertia_torque = i_w * alpha + omega.cross(i_w * omega)
            total += (force - mass * acc).dot(pv) + (torque.subs(yaw, 0) - inertia_torque).dot(pw)
        total = sp.expand(finish(total))
        rows_m.append([-total.coeff(x) for x in ud])
        rows_f.append(sp.expand(total + sum(-total.coeff(x) * x for x in ud)))
    # Reduce modulo sin² + cos² = 1 (polynomials in S = sin θ, C = cos θ), then tidy.
    S, C = sp.symbols("S C", real=True)
    trig = {sp.sin(ths): S, sp.cos(ths): C}
    back = {S: sp.sin(ths), C: sp.cos(ths)}

    def tidy(e: sp.Expr) -> sp.Expr:
        poly = sp.expand(e.subs(trig))
        _, rem = sp.reduced(poly, [C**2 + S**2 - 1], C, S)
        return sp.factor_terms(sp.collect(sp.expand(rem), [S, C])).subs(back)

    mass_matrix = sp.Matrix(rows_m).applyfunc(tidy)
    forcing = sp.Matrix(rows_f).applyfunc(tidy)
    if mass_matrix.has(yaw) or forcing.has(yaw) or mass_matrix.has(t) or forcing.has(t):
        raise RuntimeError("derivation left the heading or time in the equations")
    return Derivation(mass_matrix, forcing, sym, (ths,), (vs, wps, wys))


def check_against_model(derivation: Derivation, trials: int = 20, seed: int = 1) -> float:
    """Largest relative difference of (v̇, ω̇_p, ω̇_y) between sympy and Vehicle."""
    rng = random.Random(seed)
    sym = derivation.symbols
    (ths,) = derivation.coords
    vs, wps, wys = derivation.speeds
    worst = 0.0
    for _ in range(trials):
        p = VehicleParams(
            chassis_mass_kg=rng.uniform(50, 200),
            cg_height_m=rng.uniform(0.3, 1.5),
            pitch_inertia_kg_m2=rng.uniform(5, 40),
            yaw_inertia_kg_m2=rng.uniform(1, 10),
            roll_inertia_kg_m2=rng.uniform(5, 40),
            wheel_inertia_kg_m2=rng.uniform(0.02, 0.3),
            wheel_diameter_inertia_kg_m2=rng.uniform(0.0, 0.1),
            wheel_mass_kg=rng.uniform(1, 10),
            wheel_radius_m=rng.uniform(0.1, 0.4),
            track_width_m=rng.uniform(0.3, 1.0),
            ground_friction=rng.uniform(0.0, 0.1),
            axle_friction=rng.uniform(0.0, 0.1),
        )
        th, v, wp, wy = (
            rng.uniform(-1.2, 1.2),
            rng.uniform(-3, 3),
            rng.uniform(-2, 2),
            rng.uniform(-2, 2),
        )
        cl, cr, fl, fr, fp = (rng.uniform(-40, 40) for _ in range(5))
        values = {
            sym["M"]: p.chassis_mass_kg, sym["L"]: p.cg_height_m,
            sym["Ixx"]: p.roll_inertia_kg_m2, sym["Iyy"]: p.pitch_inertia_kg_m2,
            sym["Izz"]: p.yaw_inertia_kg_m2, sym["mw"]: p.wheel_mass_kg,
            sym["Jw"]: p.wheel_inertia_kg_m2, sym["Jwd"]: p.wheel_diameter_inertia_kg_m2,
            sym["R"]: p.wheel_radius_m, sym["D"]: p.track_width_m, sym["g"]: p.gravity_m_s2,
            sym["b"]: p.ground_friction, sym["ba"]: p.axle_friction,
            sym["CL"]: cl, sym["CR"]: cr, sym["fL"]: fl, sym["fR"]: fr, sym["fP"]: fp,
            ths: th, vs: v, wps: wp, wys: wy,
        }  # fmt: skip
        mm = derivation.mass_matrix.subs(values).evalf()
        ff = derivation.forcing.subs(values).evalf()
        expected = [float(x) for x in mm.LUsolve(ff)]
        veh = Vehicle(p, pitch_stop_rad=None)
        veh.set_state(v_m_s=v, pitch_rad=th, pitch_rate_rad_s=wp, yaw_rate_rad_s=wy)
        veh.set_disturbance(fl, fr, fp)
        got = veh.evaluate_rates(v, th, wp, wy, cl, cr)
        for e, g_ in zip(expected, got, strict=True):
            worst = max(worst, abs(e - g_) / max(1.0, abs(e)))
    return worst


def main() -> int:
    """Derive, optionally print, and check; exit status 0 when the plant model agrees."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--print", action="store_true", help="print M(q) and F(q, u)")
    args = parser.parse_args()
    der = derive()
    if args.print:
        names = ("v", "omega_p", "omega_y")
        for i, name in enumerate(names):
            print(f"row {name}: M = {list(der.mass_matrix.row(i))}")
            print(f"          F = {der.forcing[i]}")
    worst = check_against_model(der)
    ok = math.isfinite(worst) and worst < 1e-9
    print(f"largest relative difference sympy vs plant_emulator: {worst:.3e} -> "
          f"{'OK' if ok else 'MISMATCH'}")  # fmt: skip
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
