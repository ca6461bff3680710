"""Optional native build of the hot modules with mypyc (the project metadata is pyproject.toml).

A plain ``pip install .`` builds the pure-Python wheel. With ``ETWRV_MYPYC=1`` (and mypy and a C
compiler present, ``--no-build-isolation``) the modules below are compiled by mypyc from the same
source: the control step and the plant models run 3-4x faster, with bit-identical numbers
(docs/benchmarks.md, tests/test_native.py). ``tools/build-native DIR`` does this into a directory
that ``PYTHONPATH=DIR`` puts in front of the pure checkout.
"""

from __future__ import annotations

import os

from setuptools import setup

# The per-cycle code of both processes: typed, allocation-free scalar arithmetic.
NATIVE_MODULES = [
    "firmware_py/signals.py",
    "firmware_py/control/fwnn.py",
    "firmware_py/control/laws.py",
    "firmware_py/control/estimator.py",
    "firmware_py/control/step.py",
    "plant_emulator/dynamics.py",
    "plant_emulator/drive.py",
    "plant_emulator/odrive_axis.py",
    "plant_emulator/imu.py",
    "plant_emulator/plant.py",
    "plant_emulator/plant_sim.py",
]

ext_modules = []
if os.environ.get("ETWRV_MYPYC") == "1":
    from mypyc.build import mypycify

    ext_modules = mypycify(NATIVE_MODULES, opt_level="3")

setup(ext_modules=ext_modules)
