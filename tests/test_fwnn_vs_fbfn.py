"""FWNN against the FBFN baseline (issue 4: "FWNN no worse than FBFN on speed_rms_err_m_s and
yaw_settle_s", in both scenarios and the +40 kg and friction 0.05 cases).

The two controllers differ only in the basis (Mexican hat against Gaussian): same gains, rates,
initial parameters and reference shaping (docs/control.md section 7).

- Yaw settle: with the default K_y = 7 the FWNN settles faster (docs/control.md's table has
  the figures, from a committed run), in every case and on every one of 40 noise seeds; with
  the paper's K_y = 5 the FBFN does. Both orders are asserted, through the sweep's own code
  (etwrv/sweeps/yaw_gain.py) too, so the claims in docs/control.md section 7 stay checked.
- fig3's pitch and settle targets on every one of 40 noise seeds, with a margin (≤ 9.97°,
  ≤ 2.95 s), for both networks.
- The speed RMS of a single run is mostly sensor noise. Single runs scatter by about 0.5 mm/s
  from seed to seed, and either controller may be lower by a few 0.1 mm/s. So "no worse" is
  asserted as non-inferiority over noise seeds: for the paired difference d = fwnn − fbfn, the
  upper bound mean(d) + 2·SE(d) must stay at or below 0.5 mm/s (1.7 % of the 30 mm/s target).
  A FWNN worse on average by more than that margin fails, whatever the luck of one seed.
"""

from __future__ import annotations

import dataclasses
import math
import multiprocessing
import os
import statistics
from collections.abc import Iterable
from concurrent.futures import ProcessPoolExecutor
from typing import Any

import pytest

from etwrv.analysis.metrics import compute_metrics
from etwrv.runners.inprocess import run_inprocess
from etwrv.sweeps.yaw_gain import best_under, run_point
from plant_emulator.scenario import load_scenario

pytestmark = pytest.mark.slow

CASES = {"nominal": {}, "load40": {"load_mass_kg": 40.0}, "friction005": {"ground_friction": 0.05}}
SEEDS = {"fig3": range(1, 41), "fig4": range(1, 41)}
MARGIN_M_S = 0.0005


Key = tuple[str, str, str, int]  # scenario, controller, case, seed
_CACHE: dict[Key, dict[str, Any]] = {}


def _run(key: Key) -> dict[str, Any]:
    scenario, controller, case, seed = key
    sc = dataclasses.replace(load_scenario(scenario), seed=seed)
    if CASES[case]:
        sc = sc.with_plant(**CASES[case])
    result = run_inprocess(sc, controller)
    return compute_metrics(result.trace, sc, "inprocess", controller, faults=result.faults)


def _prefetch(keys: Iterable[Key]) -> None:
    """Run the missing closed loops, on every core: each run is a pure function of its key
    (deterministic), so the order and the process do not change a metric."""
    missing = [k for k in dict.fromkeys(keys) if k not in _CACHE]
    workers = min(len(missing), os.cpu_count() or 1)
    if workers <= 1:
        _CACHE.update((k, _run(k)) for k in missing)
        return
    with ProcessPoolExecutor(workers, mp_context=multiprocessing.get_context("spawn")) as pool:
        _CACHE.update(zip(missing, pool.map(_run, missing, chunksize=4), strict=True))


def _metrics(scenario: str, controller: str, case: str, seed: int) -> dict[str, Any]:
    key = (scenario, controller, case, seed)
    _prefetch([key])
    return _CACHE[key]


def _prefetch_pairs(scenario: str, case: str, seeds: Iterable[int],
                    controllers: Iterable[str] = ("fwnn", "fbfn")) -> None:
    _prefetch((scenario, c, case, s) for s in seeds for c in controllers)


def metric(scenario: str, controller: str, case: str, seed: int, key: str) -> float:
    m = _metrics(scenario, controller, case, seed)
    assert m["balanced"] is True and m["faults"] == [], (scenario, controller, case, seed)
    return float(m[key])


def upper_bound(diffs: list[float]) -> float:
    """mean + 2 standard errors of the paired differences."""
    return statistics.mean(diffs) + 2.0 * statistics.stdev(diffs) / math.sqrt(len(diffs))


def test_upper_bound_flags_a_consistently_worse_controller() -> None:
    assert upper_bound([0.001, 0.0012, 0.0009, 0.0011]) > MARGIN_M_S
    assert upper_bound([0.0003, -0.0004, 0.0002, -0.0001]) <= MARGIN_M_S


@pytest.mark.parametrize("case", list(CASES))
@pytest.mark.parametrize("scenario", ["fig3", "fig4"])
def test_fwnn_speed_rms_no_worse_than_fbfn(scenario: str, case: str) -> None:
    key = "speed_rms_err_m_s"
    _prefetch_pairs(scenario, case, SEEDS[scenario])
    diffs = [metric(scenario, "fwnn", case, s, key) - metric(scenario, "fbfn", case, s, key)
             for s in SEEDS[scenario]]
    assert upper_bound(diffs) <= MARGIN_M_S, (
        f"fwnn − fbfn over {len(diffs)} seeds: mean {statistics.mean(diffs) * 1e3:+.3f} mm/s, "
        f"bound {upper_bound(diffs) * 1e3:.3f} mm/s")


@pytest.mark.parametrize("case", list(CASES))
def test_yaw_settle_fwnn_faster_with_the_default_gains(case: str) -> None:
    """The default K_y = 7 (the FWNN's best point under the strictest specification)."""
    fwnn = metric("fig4", "fwnn", case, load_scenario("fig4").seed, "yaw_settle_s")
    fbfn = metric("fig4", "fbfn", case, load_scenario("fig4").seed, "yaw_settle_s")
    assert fwnn <= fbfn - 0.1  # 0.542 s against 0.702 s


@pytest.mark.parametrize("case", list(CASES))
def test_yaw_settle_fwnn_faster_on_every_noise_seed(case: str) -> None:
    _prefetch_pairs("fig4", case, SEEDS["fig4"])
    for seed in SEEDS["fig4"]:
        fwnn = metric("fig4", "fwnn", case, seed, "yaw_settle_s")
        fbfn = metric("fig4", "fbfn", case, seed, "yaw_settle_s")
        assert fwnn < fbfn, (case, seed, fwnn, fbfn)


def test_yaw_settle_order_at_the_papers_ky_5() -> None:
    """With the paper's K_y = 5 the FBFN settles first (its overshoot stays inside the band):
    the order depends on the shared surface gains, docs/control.md section 7."""
    fwnn = run_point("fwnn", 5.0, 1.8, 40.0)
    fbfn = run_point("fbfn", 5.0, 1.8, 40.0)
    assert fbfn["settle_s"] < fwnn["settle_s"] <= 1.25 * fbfn["settle_s"], (fwnn, fbfn)
    assert fwnn["overshoot_rad"] < fbfn["overshoot_rad"] < 0.02  # 3.7 and 8.2 mrad


def test_yaw_settle_at_ky_7_through_the_sweep() -> None:
    """The sweep's own code at the default point (worst of the 3 cases) agrees."""
    fwnn = run_point("fwnn", 7.0, 1.8, 40.0)
    fbfn = run_point("fbfn", 7.0, 1.8, 40.0)
    assert fwnn["settle_s"] <= fbfn["settle_s"] - 0.1, (fwnn, fbfn)  # 0.542 s against 0.702 s
    assert fwnn["overshoot_rad"] <= 0.005 < 0.02 < fbfn["overshoot_rad"]  # 3.7 and 22.2 mrad
    assert fwnn["peak_rate_rad_s"] <= 2.2 and fwnn["max_torque_nm"] < 50.0


@pytest.mark.parametrize("controller", ["fwnn", "fbfn"])
@pytest.mark.parametrize("case", list(CASES))
def test_fig3_targets_hold_on_every_noise_seed(controller: str, case: str) -> None:
    """Pitch ≤ 10° and settle ≤ 3 s on seeds 1–40, not only on the shipped one (measured:
    9.85–9.93° and 2.84–2.86 s at worst; before the feed-forward and the bumpless start, 3 of
    36 fwnn runs passed 10° and 1 passed 3 s)."""
    _prefetch_pairs("fig3", case, SEEDS["fig3"], [controller])
    for seed in SEEDS["fig3"]:
        m = _metrics("fig3", controller, case, seed)
        assert m["max_abs_pitch_deg"] <= 9.97, (seed, m["max_abs_pitch_deg"])
        assert m["speed_settle_s_max"] <= 2.95, (seed, m["speed_settle_s_max"])
        assert m["speed_rms_err_m_s"] <= 0.03 and m["max_abs_torque_nm"] <= 50.0


def test_best_under_picks_the_fastest_admissible_point() -> None:
    rows = [
        {"controller": "fwnn", "settle_s": 0.50, "overshoot_rad": 0.012, "peak_rate_rad_s": 2.0,
         "max_torque_nm": 47.0},
        {"controller": "fwnn", "settle_s": 0.55, "overshoot_rad": 0.004, "peak_rate_rad_s": 2.0,
         "max_torque_nm": 47.0},
        {"controller": "fwnn", "settle_s": 0.45, "overshoot_rad": 0.003, "peak_rate_rad_s": 2.6,
         "max_torque_nm": 50.0},
        {"controller": "fbfn", "settle_s": 0.40, "overshoot_rad": 0.001, "peak_rate_rad_s": 1.0,
         "max_torque_nm": 10.0},
    ]
    assert best_under(rows, "fwnn", 0.005, 2.2, 49.9) is rows[1]
    assert best_under(rows, "fwnn", 0.015, 2.2, 49.9) is rows[0]
    assert best_under(rows, "fwnn", 0.005, 2.8, 50.0) is rows[2]
    assert best_under(rows, "fwnn", 0.002, 2.8, 50.0) is None
