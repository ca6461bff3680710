"""docs/control.md and docs/fixed_point.md hold exactly what tools/control_doc.py renders from the
committed runs (docs/data/control-*.json), each run says where it came from, and the figures that
the prose quotes from those runs agree with them."""

from __future__ import annotations

import copy
import json
import re
from pathlib import Path
from typing import Any

import pytest
from tool_module import load_tool

REPO = Path(__file__).resolve().parent.parent
DATA = REPO / "docs" / "data"
N = r"([−+-]?\d+(?:\.\d+)?)"


def _tool() -> Any:
    return load_tool("control_doc")


TOOL = _tool()
CONTROL = (REPO / "docs" / "control.md").read_text(encoding="utf-8")
FIXED = (REPO / "docs" / "fixed_point.md").read_text(encoding="utf-8")


def _newest(group: str) -> dict[str, Any]:
    return dict(TOOL.newest(group)[1])


def grab(text: str, pattern: str) -> tuple[str, ...]:
    found = re.search(pattern.replace("NUM", N), text)
    assert found, f"the page no longer says: {pattern}"
    return found.groups()


def near(printed: str, actual: float) -> None:
    digits = len(printed.partition(".")[2])
    got = float(printed.replace("−", "-"))
    assert abs(got - actual) <= 0.5 * 10.0 ** -digits + 1e-9, (printed, actual)


def test_pages_are_what_the_script_renders() -> None:
    rendered = TOOL.pages()
    for key, path in TOOL.PAGES.items():
        assert rendered[key] == path.read_text(encoding="utf-8"), (
            f"{path.name} is stale: run python tools/control_doc.py doc")
    for section, (page, _, _) in TOOL.SECTIONS.items():
        begin, end = TOOL.markers(section)
        text = rendered[page]
        assert text.count(begin) == 1 and text.count(end) == 1, section


def test_every_run_names_its_command_date_commit_and_machine() -> None:
    for group in TOOL.GROUPS:
        files = sorted(DATA.glob(f"control-{group}-*.json"))
        assert files, group
        for path in files:
            doc = json.loads(path.read_text(encoding="utf-8"))
            assert doc["group"] == group and doc["command"], path.name
            assert re.fullmatch(r"[0-9a-f]{40}", doc["commit"]), path.name
            assert path.name.startswith(f"control-{group}-{doc['date_start'][:10]}"), path.name
            assert doc["machine"]["nproc"] and doc["machine"]["cpu"], path.name
            assert doc.get("runs") or doc.get("rows"), path.name


def test_a_changed_run_changes_the_page(tmp_path: Path) -> None:
    for path in DATA.glob("control-*.json"):
        (tmp_path / path.name).write_text(path.read_text(encoding="utf-8"), encoding="utf-8")
    before = TOOL.render("results", tmp_path)
    name, doc = TOOL.newest("results", tmp_path)
    changed = copy.deepcopy(doc)
    changed["runs"][0]["max_abs_pitch_deg"] = 12.345
    (tmp_path / name).write_text(json.dumps(changed), encoding="utf-8")
    after = TOOL.render("results", tmp_path)
    assert after != before and "12.345" in after
    assert "max |θ_p| 12.345° > 10°" in after  # and the miss is named


def test_misses_names_each_target() -> None:
    run = {"balanced": True, "faults": [], "max_abs_pitch_deg": 9.0, "speed_settle_s_max": 3.2,
           "speed_rms_err_m_s": 0.01, "yaw_settle_s": 0.5, "max_abs_torque_nm": 50.0}
    assert TOOL.misses(run) == ["speed settle 3.2 s > 3 s"]
    assert TOOL.misses({**run, "balanced": False, "speed_settle_s_max": None})[0] == "not balanced"


def test_record_refuses_bad_jobs(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exc:
        TOOL.main(["record", "results", "--jobs", "0"])
    assert exc.value.code == 2
    assert "--jobs" in capsys.readouterr().err


# ---------------------------------------------------------------- prose quoting the runs


def _runs(group: str, **match: Any) -> list[dict[str, Any]]:
    return [r for r in _newest(group)["runs"] if all(r[k] == v for k, v in match.items())]


def test_section_3_quotes_the_results_and_the_seeds() -> None:
    pitch, settle, worst_pitch, worst_settle, seeds = grab(
        CONTROL, r"the design below reaches NUM° and NUM s on the\s+shipped seed, at worst NUM° "
                 r"and NUM s over (\d+) noise seeds")
    (shipped,) = _runs("results", scenario="fig3", case="nominal", controller="fwnn",
                       backend="float")
    near(pitch, shipped["max_abs_pitch_deg"])
    near(settle, shipped["speed_settle_s_max"])
    over = _runs("seeds", scenario="fig3", controller="fwnn")
    assert len({r["seed"] for r in over}) == int(seeds)
    near(worst_pitch, max(r["max_abs_pitch_deg"] for r in over))
    near(worst_settle, max(r["speed_settle_s_max"] for r in over))


def test_section_7_quotes_the_results() -> None:
    lo, hi = grab(CONTROL, r"The networks' fig3 peaks sit NUM–NUM° below 10° on the shipped seed")
    peaks = [10.0 - r["max_abs_pitch_deg"] for r in _runs("results", scenario="fig3",
                                                         backend="float")
             if r["controller"] in ("fwnn", "fbfn")]
    near(lo, min(peaks))
    near(hi, max(peaks))
    p3, s3, rms3, y4 = grab(CONTROL, r"same configuration\) gives fig3 fwnn NUM°,\s+NUM s, NUM m/s "
                                     r"and fig4 fwnn NUM s")
    (f3,) = _runs("results", scenario="fig3", case="nominal", controller="fwnn", backend="fixed")
    (f4,) = _runs("results", scenario="fig4", case="nominal", controller="fwnn", backend="fixed")
    near(p3, f3["max_abs_pitch_deg"])
    near(s3, f3["speed_settle_s_max"])
    near(rms3, f3["speed_rms_err_m_s"])
    near(y4, f4["yaw_settle_s"])


def test_the_default_yaw_gains_are_the_sweeps_best_strict_point() -> None:
    from firmware_py.control.config import ControlConfig

    cfg = ControlConfig()
    spec, fwnn, _ = TOOL.spec_bests(_newest("yawsweep")["rows"])[0]
    assert spec == (0.005, 2.2, 49.9)
    assert fwnn is not None
    assert (fwnn["ky"], fwnn["rate_limit_rad_s"], fwnn["k2_nm_s_rad"]) == (
        cfg.ky, cfg.yaw_rate_limit_rad_s, cfg.k2_nm_s_rad)
    assert "K_y = 7 is the FWNN's best point under the strictest yaw specification" in CONTROL


def test_boundary_layer_quotes_the_speed_estimate_noise() -> None:
    (noise,) = grab(CONTROL, r"encoder-velocity\s+noise ≈ NUM m/s")
    (run,) = _runs("results", scenario="fig3", case="nominal", controller="fwnn",
                   backend="float")
    near(noise, run["speed_est_noise_m_s"])


def test_fixed_point_margin_quotes_the_results() -> None:
    lo, hi = grab(FIXED, r"the\s+fig3 pitch margin is NUM–NUM° for both")
    margins = [10.0 - r["max_abs_pitch_deg"] for r in _runs("results", scenario="fig3",
                                                           case="nominal", controller="fwnn")]
    near(lo, min(margins))
    near(hi, max(margins))


def test_physics_quotes_the_lockstep_fig3_end_lean() -> None:
    (lean,) = grab((REPO / "docs" / "physics.md").read_text(encoding="utf-8"),
                   r"fig3 runs \(every controller, lockstep\) end at \|θ_p\| ≈ NUM°")
    newest = sorted(DATA.glob("compare-fig3-lockstep-*.json"))[-1]
    for m in json.loads(newest.read_text(encoding="utf-8"))["compare"]:
        near(lean, m["final_abs_pitch_deg"])


def test_fixed_tracking_bounds_are_the_asserted_ones() -> None:
    import sys

    sys.path.insert(0, str(REPO / "tests"))
    import test_fixed_step as t

    section = TOOL.render("fixed-tracking")
    assert f"≤ {t.OPEN_LOOP_BOUND_NM:g} N·m; fault bits identical" in section
    assert (f"≤ {t.CLOSED_LOOP_AVG_RMS_BOUND_NM:g} N·m / ≤ {t.CLOSED_LOOP_AVG_MAX_BOUND_NM:g} N·m"
            in section)
    assert f"≤ {t.CHAOS_FACTOR:g} × the sensitivity" in section
    assert f"averaged over {t.AVG_CYCLES * 2} ms ({t.AVG_CYCLES} cycles" in section
    (mirror,) = grab(FIXED, r"the step-by-step tracking test fails \(bound\s+NUM N·m\)")
    assert float(mirror) == t.OPEN_LOOP_BOUND_NM
