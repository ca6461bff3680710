"""The sympy derivation (tools/derive_dynamics.py, Kane's method) agrees with the plant model."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import pytest

pytest.importorskip("sympy", reason="the symbolic derivation needs sympy (the test extra)")

SCRIPT = Path(__file__).resolve().parents[1] / "tools" / "derive_dynamics.py"


@pytest.mark.slow
def test_sympy_equations_match_the_plant_model() -> None:
    spec = importlib.util.spec_from_file_location("derive_dynamics", SCRIPT)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # dataclasses look their module up there
    spec.loader.exec_module(module)
    derivation = module.derive()
    # Structure: block-diagonal mass matrix (yaw decoupled from travel/pitch in the inertia).
    mm = derivation.mass_matrix
    assert mm[0, 2] == 0 and mm[1, 2] == 0 and mm[2, 0] == 0 and mm[2, 1] == 0
    worst = module.check_against_model(derivation, trials=12, seed=5)
    assert worst < 1e-9
