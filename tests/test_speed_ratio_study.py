"""tools/speed_ratio_study.py: the committed study is what docs/safety.md shows, its figures
are what the code gives now (lockstep is deterministic), and what the page says of them holds."""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest
from tool_module import load_tool

ROOT = Path(__file__).resolve().parents[1]
DATA = ROOT / "docs" / "data" / "speed-ratio-study.json"


@pytest.fixture(scope="module")
def study():  # type: ignore[no-untyped-def]
    return load_tool("speed_ratio_study"), json.loads(DATA.read_text())


def _section() -> str:
    page = (ROOT / "docs" / "safety.md").read_text()
    m = re.search(r"<!-- speed-ratio-study -->\n(.*?)<!-- /speed-ratio-study -->", page, re.S)
    assert m, "docs/safety.md lost its speed-ratio-study section"
    return m.group(1)


def test_page_is_the_rendering_of_the_committed_study(study) -> None:  # type: ignore[no-untyped-def]
    tool, data = study
    assert _section() == tool.render(data), (
        "docs/safety.md's speed-ratio table differs from the committed study: "
        "paste `python tools/speed_ratio_study.py render` between the markers")


def test_study_covers_the_cases_and_seeds_it_names(study) -> None:  # type: ignore[no-untyped-def]
    tool, data = study
    assert [r["case"] for r in data["rows"]] == [label for label, _, _ in tool.CASES]
    n = len(data["seeds"])
    assert n >= 8
    for r in data["rows"]:
        assert len(r["speed_rms_mm_s"]) == len(r["ratio_by_seed"]) == n
        assert r["seeds_over_1_5"] == sum(x > 1.5 for x in r["ratio_by_seed"])


def test_what_the_page_says_of_the_figures(study) -> None:  # type: ignore[no-untyped-def]
    _, data = study
    rows = {r["case"]: r for r in data["rows"]}
    base = rows["no fault"]["speed_rms_mm_s"]
    riding = [r for r in data["rows"] if not r["case"].startswith("standing")]
    standing = [r for r in data["rows"] if r["case"].startswith("standing")]
    assert len(riding) == 7 and len(standing) == 5
    # "Riding, pooled over the seeds ..., every case is within the 1.5x bar; seed by seed some
    # are not. Standing, 20 % loss is not: the loss adds a few mm/s in both, on a smaller
    # no-fault error standing."
    assert all(r["pooled_ratio"] <= 1.5 for r in riding)
    assert any(r["seeds_over_1_5"] > 0 for r in riding)
    for r in standing:
        assert (r["pooled_ratio"] > 1.5) == ("loss 20 %" in r["case"]), r["case"]
    still = rows["standing: no fault"]["speed_rms_mm_s"]
    assert sum(still) < sum(base)
    for r in data["rows"]:
        ref = still if r["case"].startswith("standing") else base
        added = sum(r["speed_rms_mm_s"]) / len(ref) - sum(ref) / len(ref)
        assert added < 5.0, r["case"]  # a few mm/s
    # "The campaign's seed, 3, gives the smallest no-fault riding error of these seeds."
    assert data["seeds"][0] == 3 and base[0] == min(base)
    # "the low-frequency pull grows with the predicted fraction" (loss: frames and samples).
    for a, b in (("loss 5 % of frames", "loss 20 % of frames"),
                 ("loss 5 % of samples", "loss 20 % of samples")):
        assert rows[a]["predicted_fraction"] < rows[b]["predicted_fraction"]
        assert rows["no fault"]["pull_lf_mrad"] < rows[a]["pull_lf_mrad"] < rows[b]["pull_lf_mrad"]
    # "a 1 ms jitter stays within its sample in lockstep, so that row is the no-fault run"
    assert rows["jitter 1 ms"]["speed_rms_mm_s"] == base
    # a frame lost with p loses the tilt filter's sample with p: a sample with its TX2 is
    # taken (0a3d8a2)
    assert rows["loss 20 % of frames"]["predicted_fraction"] == pytest.approx(0.20, abs=0.03)
    assert rows["loss 20 % of samples"]["predicted_fraction"] == pytest.approx(0.20, abs=0.03)


def test_the_earlier_study_the_page_compares_with() -> None:
    """The pooled ratios the page quotes for the study at 7ad6a94 (before the disturbance was
    learnt across gaps) are its committed data file's."""
    page = re.sub(r"\s+", " ", (ROOT / "docs" / "safety.md").read_text())
    m = re.search(r"\[data/(speed-ratio-study-7ad6a94\.json)\]\([^)]*\), pooled: ([\d., and]+)×"
                  r", the fault rows in the table's order but jitter 1 ms", page)
    assert m, "docs/safety.md no longer quotes the study at 7ad6a94"
    old = json.loads((ROOT / "docs" / "data" / m.group(1)).read_text())
    want = [r["pooled_ratio"] for r in old["rows"]
            if r["case"] not in ("no fault", "standing: no fault", "jitter 1 ms")]
    got = [float(x) for x in re.split(r", and |, | and ", m.group(2).strip())]
    assert got == [round(x, 2) for x in want]
    assert old["commit"].startswith("7ad6a94")


def test_the_committed_figures_are_what_the_code_gives(study) -> None:  # type: ignore[no-untyped-def]
    """One seed of two cases again: the lockstep rig is deterministic, so a change in the
    firmware or the plant that moves these figures must re-record the study."""
    tool, data = study
    rows = {r["case"]: r for r in data["rows"]}
    seed = data["seeds"][0]
    for label, name, extra in tool.CASES:
        if label not in ("no fault", "loss 20 % of samples"):
            continue
        got = tool.measure((label, name, extra, seed))
        assert got["speed_rms_mm_s"] == pytest.approx(rows[label]["speed_rms_mm_s"][0],
                                                      rel=1e-9), (
            f"{label}: the study is stale; re-run `python tools/speed_ratio_study.py record`")


RESIDUAL = ROOT / "docs" / "data" / "speed-ratio-residual.json"


def _residual_section() -> str:
    page = (ROOT / "docs" / "safety.md").read_text()
    m = re.search(r"<!-- speed-ratio-residual -->\n(.*?)<!-- /speed-ratio-residual -->", page,
                  re.S)
    assert m, "docs/safety.md lost its speed-ratio-residual section"
    return m.group(1)


def test_page_is_the_rendering_of_the_committed_residual(study) -> None:  # type: ignore[no-untyped-def]
    tool, _ = study
    assert _residual_section() == tool.render_residual(json.loads(RESIDUAL.read_text())), (
        "docs/safety.md's residual table differs from the committed data: paste "
        "`python tools/speed_ratio_study.py render-residual` between the markers")


def test_what_the_page_says_of_the_residual(study) -> None:  # type: ignore[no-untyped-def]
    tool, data = study
    res = json.loads(RESIDUAL.read_text())
    assert res["seeds"] == data["seeds"]
    rows = {r["case"]: r for r in res["rows"]}
    assert list(rows) == ["riding: no fault", "standing: no fault",
                          "standing, ideal IMU: no fault"]
    for r in rows.values():
        assert len(r["residual_autocorr"]) == len(r["torque_autocorr"]) == tool.LAGS
        # "θ_acc is wrong by tens of mrad on every sample ... its correlation with the v̇
        # error is +0.99"
        assert r["residual_std_mrad"] > 10.0
        assert r["corr_accel_error"] > 0.985
        # "its autocorrelation turns negative within 2-4 cycles"
        assert min(r["residual_autocorr"][1:4]) < -0.2
    # "the torque ... moves by 5-6 N·m ...; with an ideal IMU ... 2.8 N·m and θ_acc's error
    # is 21.5 mrad"
    for name in ("riding: no fault", "standing: no fault"):
        assert 4.5 < rows[name]["torque_sum_std_nm"] < 6.5, name
    ideal = rows["standing, ideal IMU: no fault"]
    assert round(ideal["torque_sum_std_nm"], 1) == 2.8
    assert round(ideal["residual_std_mrad"], 1) == 21.5
    assert ideal["residual_std_mrad"] < rows["standing: no fault"]["residual_std_mrad"]


def test_the_committed_residual_is_what_the_code_gives(study) -> None:  # type: ignore[no-untyped-def]
    tool, _ = study
    res = json.loads(RESIDUAL.read_text())
    seed = res["seeds"][0]
    got = tool.measure_residual(("loss-imu-20pct-standing", seed, False))
    row = next(r for r in res["rows"] if r["case"] == "standing: no fault")
    assert got["residual_std_mrad"] == pytest.approx(row["residual_std_mrad_by_seed"][0],
                                                     rel=1e-9), (
        "the residual data is stale; re-run `python tools/speed_ratio_study.py residual "
        "--seeds 3-18`")


def test_the_superseded_samples_figures_the_page_quotes() -> None:
    """The jitter rows before and after superseded samples got their pull back (64f8658): the
    study at f516266 against the one at 64f8658, as docs/safety.md quotes them; the committed
    study's jitter rows are still the 64f8658 ones."""
    page = re.sub(r"\s+", " ", (ROOT / "docs" / "safety.md").read_text())
    data = ROOT / "docs" / "data"
    old = {r["case"]: r for r in json.loads(
        (data / "speed-ratio-study-f516266.json").read_text())["rows"]}
    new = {r["case"]: r for r in json.loads(
        (data / "speed-ratio-study-64f8658.json").read_text())["rows"]}
    now = {r["case"]: r for r in json.loads(DATA.read_text())["rows"]}
    assert json.loads((data / "speed-ratio-study-f516266.json").read_text())[
        "commit"].startswith("f516266")
    ride, still = "jitter 3 ms", "standing: jitter 3 ms"
    for case in (ride, still):
        assert now[case] == new[case], case
    m = re.search(r"3 ms of jitter read ([\d.]+)× riding and ([\d.]+)× standing pooled \((\d+) "
                  r"and (\d+) seeds of 16 over 1\.5×\), now ([\d.]+)× and ([\d.]+)× \((\d+) and "
                  r"(\d+)\)", page)
    assert m, "docs/safety.md no longer compares the jitter rows with the f516266 study"
    want = [round(old[ride]["pooled_ratio"], 2), round(old[still]["pooled_ratio"], 2),
            old[ride]["seeds_over_1_5"], old[still]["seeds_over_1_5"],
            round(new[ride]["pooled_ratio"], 2), round(new[still]["pooled_ratio"], 2),
            new[ride]["seeds_over_1_5"], new[still]["seeds_over_1_5"]]
    assert [float(x) for x in m.groups()] == want
    m = re.search(r"the low-frequency pull fell from ([\d.]+) to ([\d.]+) mrad riding and from "
                  r"([\d.]+) to ([\d.]+) mrad standing", page)
    assert m
    assert [float(x) for x in m.groups()] == [
        round(old[ride]["pull_lf_mrad"], 3), round(new[ride]["pull_lf_mrad"], 3),
        round(old[still]["pull_lf_mrad"], 3), round(new[still]["pull_lf_mrad"], 3)]
    # tests/test_superseded_samples.py runs seeds 3-6 of the standing case, with and without.
    m = re.search(r"seeds 3-6: ([\d.]+) against ([\d.]+) mm/s without the superseded", page)
    assert m
    assert [float(x) for x in m.groups()] == [
        round(sum(new[still]["speed_rms_mm_s"][:4]) / 4, 2),
        round(sum(old[still]["speed_rms_mm_s"][:4]) / 4, 2)]
    for case in old:
        if "jitter 3" not in case:  # no sample is superseded without jitter in lockstep
            assert old[case]["speed_rms_mm_s"] == new[case]["speed_rms_mm_s"], case


def test_the_partial_samples_figures_the_page_quotes() -> None:
    """Before and after a sample with its TX2 was taken (0a3d8a2): the study at 64f8658 against
    the committed one, as docs/safety.md quotes them."""
    page = re.sub(r"\s+", " ", (ROOT / "docs" / "safety.md").read_text())
    before = json.loads((ROOT / "docs" / "data" / "speed-ratio-study-64f8658.json").read_text())
    assert before["commit"].startswith("64f8658")
    old = {r["case"]: r for r in before["rows"]}
    new = {r["case"]: r for r in json.loads(DATA.read_text())["rows"]}
    m = re.search(r"the predicted cycles fell from (\d+) to (\d+) % at 5 % of frames and from "
                  r"(\d+) to (\d+) % at 20 %; standing, the pooled ratio went from ([\d.]+)× to "
                  r"([\d.]+)× at 5 % \(seeds over 1\.5×: (\d+) to (\d+)\) and from ([\d.]+)× to "
                  r"([\d.]+)× at 20 % \((\d+) to (\d+)\); riding, from ([\d.]+)× to ([\d.]+)× at "
                  r"5 % \((\d+) to (\d+)\) and from ([\d.]+)× to ([\d.]+)× at 20 % \((\d+) to "
                  r"(\d+)\)", page)
    assert m, "docs/safety.md no longer compares the loss rows with the 64f8658 study"
    f5, f20 = "loss 5 % of frames", "loss 20 % of frames"
    want: list[float] = [round(old[f5]["predicted_fraction"] * 100),
                         round(new[f5]["predicted_fraction"] * 100),
                         round(old[f20]["predicted_fraction"] * 100),
                         round(new[f20]["predicted_fraction"] * 100)]
    for case in ("standing: " + f5, "standing: " + f20, f5, f20):
        want += [round(old[case]["pooled_ratio"], 2), round(new[case]["pooled_ratio"], 2),
                 old[case]["seeds_over_1_5"], new[case]["seeds_over_1_5"]]
    assert [float(x) for x in m.groups()] == want
    # "The rows with whole samples lost, the jitter rows and the no-fault rows are the same to
    # the last digit."
    for case in old:
        if "frames" not in case:
            assert old[case]["speed_rms_mm_s"] == new[case]["speed_rms_mm_s"], case
        else:
            assert old[case]["speed_rms_mm_s"] != new[case]["speed_rms_mm_s"], case
    # tests/test_partial_samples.py runs seeds 3-6 of the standing 5 % case, with and without.
    m = re.search(r"seeds 3-6: ([\d.]+) against ([\d.]+) mm/s without partial samples", page)
    assert m
    case = "standing: " + f5
    assert [float(x) for x in m.groups()] == [
        round(sum(new[case]["speed_rms_mm_s"][:4]) / 4, 2),
        round(sum(old[case]["speed_rms_mm_s"][:4]) / 4, 2)]
