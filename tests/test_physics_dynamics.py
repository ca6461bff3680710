"""Nonlinear vehicle dynamics: conservation, symmetry, linearisation, fall, steady lean."""

from __future__ import annotations

import math

import pytest

from plant_emulator.dynamics import (
    PITCH_RAD,
    V_M_S,
    WHEEL_LEFT_RAD,
    WHEEL_RIGHT_RAD,
    YAW_RAD,
    YAW_RATE_RAD_S,
    Vehicle,
)
from plant_emulator.linearize import (
    linearize,
    paper_disturbance_to_physical,
    steady_lean_acceleration_m_s2,
    steady_lean_torque_nm,
)
from plant_emulator.params import MassProperties, VehicleParams

DT = 0.002
SUB = 4


def test_energy_conserved_in_free_3d_motion() -> None:
    """No friction, no input: pitching and turning at once for 10 s keeps the energy."""
    p = VehicleParams(ground_friction=0.0, axle_friction=0.0, wheel_diameter_inertia_kg_m2=0.02)
    veh = Vehicle(p, pitch_stop_rad=None)
    veh.set_state(v_m_s=0.4, pitch_rad=0.3, pitch_rate_rad_s=-0.5, yaw_rate_rad_s=1.2)
    e0 = veh.energy_j()
    worst = 0.0
    yaw_rates = []
    pitches = []
    for _ in range(int(10.0 / DT)):
        veh.step(0.0, 0.0, DT, SUB)
        worst = max(worst, abs(veh.energy_j() - e0))
        yaw_rates.append(veh.state[YAW_RATE_RAD_S])
        pitches.append(veh.state[PITCH_RAD])
    assert worst / abs(e0) < 1e-6
    # The motion really is coupled 3-D: the pendulum swings through large angles and the yaw
    # rate changes with the pitch (inertia I_y(θ_p) and the ω_p·ω_y, v·ω_y terms).
    assert max(pitches) - min(pitches) > 3.0
    assert max(yaw_rates) - min(yaw_rates) > 0.3


def test_energy_balance_with_friction_and_torque_decreases_as_it_should() -> None:
    """With friction only (no torque) the energy never increases."""
    p = VehicleParams(ground_friction=0.05, axle_friction=0.02)
    veh = Vehicle(p, pitch_stop_rad=None)
    veh.set_state(v_m_s=1.0, pitch_rad=0.05, yaw_rate_rad_s=0.8)
    last = veh.energy_j()
    for _ in range(500):
        veh.step(0.0, 0.0, DT, SUB)
        e = veh.energy_j()
        assert e <= last + 1e-9
        last = e


def _jacobian_check(p: VehicleParams) -> None:
    lin = linearize(p)
    veh = Vehicle(p)
    h = 1e-6

    def rates(x: list[float], dist: tuple[float, float, float] = (0.0, 0.0, 0.0)) -> tuple:
        veh.set_disturbance(*dist)
        v, th, wp, wy, c_theta, c_y = x
        return veh.evaluate_rates(v, th, wp, wy, 0.5 * (c_theta + c_y), 0.5 * (c_theta - c_y))

    def d(i: int) -> tuple[float, float, float]:
        xp = [0.0] * 6
        xm = [0.0] * 6
        xp[i], xm[i] = h, -h
        fp, fm = rates(xp), rates(xm)
        return tuple((a - b) / (2 * h) for a, b in zip(fp, fm, strict=True))

    def dd(i: int) -> tuple[float, float, float]:
        zp = [0.0, 0.0, 0.0]
        zm = [0.0, 0.0, 0.0]
        zp[i], zm[i] = h, -h
        fp, fm = rates([0.0] * 6, tuple(zp)), rates([0.0] * 6, tuple(zm))
        return tuple((a - b) / (2 * h) for a, b in zip(fp, fm, strict=True))

    tol = dict(rel=1e-6, abs=1e-8)
    dv, dth, dwp, dwy, dct, dcy = (d(i) for i in range(6))
    assert dv[0] == pytest.approx(lin.A22, **tol)
    assert dv[1] == pytest.approx(lin.A42, **tol)
    assert dth[0] == pytest.approx(lin.A23, **tol)
    assert dth[1] == pytest.approx(lin.A43, **tol)
    assert dwp[0] == pytest.approx(lin.A24, **tol)
    assert dwp[1] == pytest.approx(lin.A44, **tol)
    assert dwy[2] == pytest.approx(lin.A66, **tol)
    assert dct[0] == pytest.approx(lin.B2, **tol)
    assert dct[1] == pytest.approx(lin.B4, **tol)
    assert dcy[2] == pytest.approx(lin.B6, **tol)
    # The pitch/travel and yaw subsystems decouple at upright.
    for col in (dv, dth, dwp, dct):
        assert col[2] == pytest.approx(0.0, abs=1e-9)
    for col in (dwy, dcy):
        assert col[0] == pytest.approx(0.0, abs=1e-9)
        assert col[1] == pytest.approx(0.0, abs=1e-9)
    fl, fr, fp = dd(0), dd(1), dd(2)
    assert fl[0] == pytest.approx(lin.B23, **tol)
    assert fr[0] == pytest.approx(lin.B24, **tol)
    assert fp[0] == pytest.approx(lin.B25, **tol)
    assert fl[1] == pytest.approx(lin.B43, **tol)
    assert fr[1] == pytest.approx(lin.B44, **tol)
    assert fp[1] == pytest.approx(lin.B45, **tol)
    assert fl[2] == pytest.approx(lin.B63, **tol)
    assert fr[2] == pytest.approx(lin.B64, **tol)
    assert fp[2] == pytest.approx(0.0, abs=1e-9)


@pytest.mark.parametrize(
    "params",
    [
        VehicleParams(),
        VehicleParams().with_load(20.0),
        VehicleParams().with_load(20.0, 1.6),
        VehicleParams(ground_friction=0.05, axle_friction=0.04, wheel_diameter_inertia_kg_m2=0.05),
    ],
    ids=["table1", "load20", "load20_high", "axle_friction"],
)
def test_numerical_jacobian_equals_linearisation(params: VehicleParams) -> None:
    _jacobian_check(params)


def test_linearisation_signs_follow_the_conventions() -> None:
    for p in (VehicleParams(), VehicleParams().with_load(20.0), VehicleParams(ground_friction=0)):
        lin = linearize(p)
        assert lin.A22 <= 0 and lin.A23 < 0 and lin.A43 > 0 and lin.A66 <= 0
        assert lin.B2 > 0 and lin.B4 < 0 and lin.B6 > 0


def test_load_at_cg_changes_mass_not_cg_height() -> None:
    p0 = MassProperties.from_params(VehicleParams())
    p1 = MassProperties.from_params(VehicleParams().with_load(20.0))
    p2 = MassProperties.from_params(VehicleParams().with_load(20.0, 2.0))
    assert p1.mass_kg == pytest.approx(155.0) and p1.cg_height_m == pytest.approx(1.0)
    assert p1.pitch_inertia_kg_m2 == pytest.approx(p0.pitch_inertia_kg_m2)
    assert p2.cg_height_m == pytest.approx((135.0 + 40.0) / 155.0)
    # Parallel axis: J = J0 + M(L−L')² + m(h−L')² about the new CG.
    lc = p2.cg_height_m
    assert p2.pitch_inertia_kg_m2 == pytest.approx(27.6 + 135 * (1 - lc) ** 2 + 20 * (2 - lc) ** 2)
    assert p2.jp == pytest.approx(27.6 + 135 * 1.0 + 20 * 4.0)


def _fall_time(p: VehicleParams, pitch0_deg: float) -> float:
    veh = Vehicle(p)
    veh.set_state(pitch_rad=math.radians(pitch0_deg))
    t = 0.0
    while abs(veh.state[PITCH_RAD]) < math.radians(45.0):
        veh.step(0.0, 0.0, DT, SUB)
        t += DT
        assert t < 5.0
    return t


def test_falls_from_minus_3_8_deg_within_paper_window() -> None:
    p = VehicleParams()
    t = _fall_time(p, -3.8)
    assert 0.5 <= t <= 0.8
    # Cross-check against the linear pendulum θ = θ0·cosh(√A43·t): it reaches 45° earlier,
    # since sin θ < θ and the coupling M·L·cos θ weakens as the chassis falls.
    t_lin = math.acosh(45.0 / 3.8) / math.sqrt(linearize(p).A43)
    assert t_lin < t < t_lin + 0.1
    veh = Vehicle(p)
    veh.set_state(pitch_rad=math.radians(-3.8))
    veh.step(0.0, 0.0, 0.02)
    assert veh.state[PITCH_RAD] < math.radians(-3.8)  # falls backwards, the way it leans


def test_pitch_stop_keeps_a_fallen_vehicle_finite() -> None:
    veh = Vehicle(VehicleParams(), pitch_stop_rad=1.4)
    veh.set_state(pitch_rad=0.1)
    for _ in range(2000):
        veh.step(0.0, 0.0, DT, SUB)
    assert veh.fallen
    assert veh.state[PITCH_RAD] == pytest.approx(1.4)
    assert all(math.isfinite(x) for x in veh.state)


def test_equal_torques_give_no_yaw() -> None:
    veh = Vehicle(VehicleParams())
    veh.set_state(pitch_rad=0.02, pitch_rate_rad_s=0.1)
    for _ in range(500):
        veh.step(12.0, 12.0, DT, SUB)
    assert veh.state[YAW_RAD] == 0.0 and veh.state[YAW_RATE_RAD_S] == 0.0
    assert veh.state[WHEEL_LEFT_RAD] == pytest.approx(veh.state[WHEEL_RIGHT_RAD], abs=1e-12)
    assert veh.state[V_M_S] != 0.0


def test_opposite_torques_from_rest_turn_in_place() -> None:
    p = VehicleParams()
    veh = Vehicle(p)
    c_y = 10.0
    t_end = 1.0
    for _ in range(int(t_end / DT)):
        veh.step(0.5 * c_y, -0.5 * c_y, DT, SUB)
    x, v, th, wp, yaw, wy, pl, pr = veh.state
    assert abs(x) < 1e-12 and abs(v) < 1e-12 and abs(th) < 1e-12 and abs(wp) < 1e-12
    lin = linearize(p)
    expected = lin.B6 * c_y / -lin.A66 * (1.0 - math.exp(lin.A66 * t_end))
    assert wy == pytest.approx(expected, rel=1e-9)
    assert wy > 0  # C_L > C_R: left wheel ahead, turning right
    assert pl == pytest.approx(-pr, abs=1e-12)
    assert pl - pr == pytest.approx(yaw * p.track_width_m / p.wheel_radius_m, rel=1e-9)


def test_steady_lean_torque_zeroes_the_pitch_acceleration() -> None:
    """At any lean and speed, the predicted torque gives ω̇_p = 0 and the predicted v̇."""
    for p in (VehicleParams(), VehicleParams(axle_friction=0.04).with_load(20.0, 1.3)):
        veh = Vehicle(p)
        for deg in (-10.0, -3.8, 0.0, 1.0, 3.8, 12.0):
            for v in (-1.0, 0.0, 0.8, 3.0):
                th = math.radians(deg)
                c = steady_lean_torque_nm(p, th, v)
                vd, wpd, wyd = veh.evaluate_rates(v, th, 0.0, 0.0, 0.5 * c, 0.5 * c)
                assert wpd == pytest.approx(0.0, abs=1e-12)
                assert wyd == 0.0
                assert vd == pytest.approx(steady_lean_acceleration_m_s2(p, th, v), rel=1e-12)


@pytest.mark.parametrize(("friction", "t_end", "tol"), [(0.0, 2.0, 1e-9), (0.03, 1.0, 1e-6)])
def test_constant_lean_of_3_8_deg_held_in_simulation(
    friction: float, t_end: float, tol: float
) -> None:
    """The lean is an unstable equilibrium: held open loop only as long as the torque is exact.
    With friction the torque changes with v, so the zero-order hold (value at mid-step speed)
    leaves an O(dt²) residue that the instability amplifies; hence the shorter horizon."""
    p = VehicleParams(ground_friction=friction).with_load(20.0)
    theta = math.radians(3.8)
    veh = Vehicle(p)
    veh.set_state(pitch_rad=theta)
    for _ in range(int(t_end / DT)):
        v = veh.state[V_M_S]
        v_mid = v + 0.5 * DT * steady_lean_acceleration_m_s2(p, theta, v)
        c = steady_lean_torque_nm(p, theta, v_mid)
        veh.step(0.5 * c, 0.5 * c, DT, SUB)
    assert veh.state[PITCH_RAD] == pytest.approx(theta, abs=tol)
    mp = MassProperties.from_params(p)
    a0 = mp.m12 * p.gravity_m_s2 * math.sin(theta)
    a0 /= mp.m11 * p.wheel_radius_m + mp.m12 * math.cos(theta)
    if friction == 0.0:
        assert veh.state[V_M_S] == pytest.approx(a0 * t_end, rel=1e-9)
    else:
        assert 0.99 * a0 * t_end < veh.state[V_M_S] < a0 * t_end
    # The torque that holds a lean forward is positive, and at upright it is zero.
    assert steady_lean_torque_nm(p, theta) > 0.0
    assert steady_lean_torque_nm(p, 0.0) == 0.0


def test_paper_disturbances_map_back_to_f2_f4_f6() -> None:
    for p in (VehicleParams(), VehicleParams().with_load(20.0)):
        fl, fr, fp = paper_disturbance_to_physical(p, 0.5, 0.5, 0.5)
        veh = Vehicle(p)
        veh.set_disturbance(fl, fr, fp)
        vd, wpd, wyd = veh.evaluate_rates(0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
        assert (vd, wpd, wyd) == pytest.approx((0.5, 0.5, 0.5), rel=1e-12)
        assert paper_disturbance_to_physical(p, 0.0, 0.0, 0.0) == (0.0, 0.0, 0.0)
    with pytest.raises(ValueError, match="f4"):
        paper_disturbance_to_physical(VehicleParams(), 0.0, math.nan, 0.0)


@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("chassis_mass_kg", 0.0),
        ("chassis_mass_kg", -135.0),
        ("wheel_mass_kg", 0.0),
        ("wheel_radius_m", 0.0),
        ("track_width_m", -0.6),
        ("cg_height_m", math.nan),
        ("pitch_inertia_kg_m2", 0.0),
        ("yaw_inertia_kg_m2", -1.0),
        ("roll_inertia_kg_m2", math.inf),
        ("wheel_inertia_kg_m2", 0.0),
        ("ground_friction", -0.01),
        ("load_mass_kg", -20.0),
        ("gear_ratio", 0.0),
        ("load_height_m", math.nan),
        ("chassis_mass_kg", True),
    ],
)
def test_bad_parameters_are_rejected_naming_the_field(field: str, value: float) -> None:
    with pytest.raises(ValueError, match=field):
        VehicleParams(**{field: value})


def test_load_below_the_axle_that_inverts_the_pendulum_is_rejected() -> None:
    with pytest.raises(ValueError, match="load_height_m"):
        VehicleParams().with_load(200.0, -1.0)


def test_bad_inputs_raise_and_leave_the_state_unchanged() -> None:
    veh = Vehicle(VehicleParams())
    veh.set_state(v_m_s=0.3, pitch_rad=0.01)
    before = list(veh.state)
    with pytest.raises(ValueError, match="torques"):
        veh.step(math.nan, 0.0, DT)
    with pytest.raises(ValueError, match="dt_s"):
        veh.step(0.0, 0.0, 0.0)
    with pytest.raises(ValueError, match="substeps"):
        veh.step(0.0, 0.0, DT, 0)
    with pytest.raises(ValueError, match="chassis_nm"):
        veh.set_disturbance(0.0, 0.0, math.inf)
    with pytest.raises(ValueError, match="pitch_rad"):
        veh.set_state(pitch_rad=math.nan)
    assert veh.state == before
    with pytest.raises(TypeError):
        Vehicle({"chassis_mass_kg": 1.0})  # type: ignore[arg-type]


def test_wheel_angles_follow_rolling_without_slip() -> None:
    p = VehicleParams()
    veh = Vehicle(p)
    veh.set_state(pitch_rad=0.01)
    for _ in range(400):
        veh.step(15.0, 5.0, DT, SUB)
    x, v, th, _, yaw, wy, pl, pr = veh.state
    r, d = p.wheel_radius_m, p.track_width_m
    assert r * (pl + pr) / 2 == pytest.approx(x, rel=1e-12, abs=1e-12)
    assert r * (pl - pr) / d == pytest.approx(yaw, rel=1e-12, abs=1e-12)
    wl, wr = veh.wheel_rates_rad_s()
    assert r * (wl + wr) / 2 == pytest.approx(v) and r * (wl - wr) / d == pytest.approx(wy)
    assert veh.wheel_rel_angles_rad() == (pl - th, pr - th)
