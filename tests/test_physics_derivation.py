"""The sympy derivation (tools/derive_dynamics.py, Kane's method) agrees with the plant model."""

from __future__ import annotations

from pathlib import Path

import pytest
from tool_module import load_tool

pytest.importorskip("sympy", reason="the symbolic derivation needs sympy (the test extra)")

SCRIPT = Path(__file__).resolve().parents[1] / "tools" / "derive_dynamics.py"


@pytest.mark.slow
def test_sympy_equations_match_the_plant_model() -> None:
    module = load_tool("derive_dynamics")
    derivation = module.derive()
    # Structure: block-diagonal mass matrix (yaw decoupled from travel/pitch in the inertia).
    mm = derivation.mass_matrix
    assert mm[0, 2] == 0 and mm[1, 2] == 0 and mm[2, 0] == 0 and mm[2, 1] == 0
    worst = module.check_against_model(derivation, trials=12, seed=5)
    assert worst < 1e-9
