"""The hot paths allocate nothing of ours and create no numpy arrays, proven by measurement.

After a warm-up, 100,000 control steps of each backend (float, fixed) and 100,000 encode and
decode calls of the codec leave no net allocated blocks (etwrv.bench_alloc: up to the constant
STATE_NOISE_BLOCKS of free-list/small-int noise that does not grow with the number of calls; a
per-call object would leave 100,000). Two probes: tracemalloc snapshots filtered to the
project's own files (attribution: which line allocates), and the interpreter's block count over
the full 100,000 calls. tracemalloc makes every int/float allocation ~10× dearer, and the
fixed-point backend allocates a Python int per operation, so the traced run is shorter for
it (TRACED_STEPS; ETWRV_ALLOC_FULL=1 traces 100,000 of each: ~1.5 min float, ~13 min fixed
on the 2-core VM). A profile hook and an object-graph walk show that no numpy array is created
per step. The inputs vary every cycle (a 97-sample loop of sensor values, commands switching)
so that the adaptive paths, the dead zone and the saturation branches all run.
"""

from __future__ import annotations

import os
from collections.abc import Callable

import pytest

from etwrv.bench import step_driver
from etwrv.bench_alloc import STATE_NOISE_BLOCKS, net_blocks, noise_bound, numpy_use, process_blocks
from etwrv_can.codec import Codec
from firmware_py.control.config import ControlConfig
from firmware_py.fixed.select import BACKENDS, make_control_step
from firmware_py.signals import Commands, Measurements, TorqueOutput

N_STEPS = 100_000
N_FRAMES = 100_000
_FULL = os.environ.get("ETWRV_ALLOC_FULL") == "1"
TRACED_STEPS = {"float": N_STEPS if _FULL else 20_000, "fixed": N_STEPS if _FULL else 2_000}
PERIOD = 97


def _driver(backend: str) -> tuple[Callable[[], None], Callable[[], None], list[object]]:
    """One step on the next row of etwrv.bench's varying input stream, and a rewind."""
    step = make_control_step(ControlConfig(), "fwnn", backend)
    one, rewind = step_driver(step)
    slots = [c.cell_contents for c in one.__closure__ or ()
             if isinstance(c.cell_contents, Measurements | Commands | TorqueOutput)]
    assert len(slots) == 3
    return one, rewind, [step, *slots]


@pytest.mark.slow
@pytest.mark.parametrize("backend", BACKENDS)
def test_control_step_allocates_nothing(backend: str) -> None:
    one, rewind, roots = _driver(backend)
    bound = noise_bound(roots)  # one block per numeric state value + headroom
    assert bound < N_STEPS // 100
    traced = net_blocks(one, TRACED_STEPS[backend], warmup=500, reset=rewind)
    assert abs(traced) <= bound, traced
    rewind()
    whole = process_blocks(one, N_STEPS, warmup=500)
    assert abs(whole) <= bound, whole
    step = roots[0]
    assert step.cycles == N_STEPS + 500  # type: ignore[attr-defined]
    assert step.fault & 0b11 == 0  # type: ignore[attr-defined]  # no non-finite in or out


@pytest.mark.parametrize("backend", BACKENDS)
def test_control_step_creates_no_numpy_arrays(backend: str) -> None:
    one, _, roots = _driver(backend)
    for _ in range(500):
        one()
    per_step, offenders = numpy_use(one, 2000, roots)
    assert per_step == 0.0, offenders


def test_the_probes_catch_allocation_and_numpy() -> None:
    """The probes are not vacuous: a leaking function and a numpy function are caught."""
    import numpy as np

    from firmware_py.control.fwnn import WaveletNetwork

    kept: list[object] = []
    n = 200
    assert net_blocks(lambda: kept.append(WaveletNetwork(2, 2, (1.0, 1.0))), n, warmup=0) >= n
    assert process_blocks(lambda: kept.append([0.5]), n, warmup=0) >= n
    transient: list[object] = []
    assert net_blocks(lambda: transient.append([1, 2]), n, warmup=0) == 0  # not project code
    per_step, offenders = numpy_use(lambda: np.zeros(3), 10, [])
    assert per_step >= 1.0 and offenders
    per_step, _ = numpy_use(lambda: None, 10, [np.zeros(2)])
    assert per_step > 0.0


def _codec_drivers() -> list[tuple[str, Callable[[], object]]]:
    codec = Codec()
    torque = codec.odrive("Set_Input_Torque", 0)
    enc = codec.odrive("Get_Encoder_Estimates", 1)
    imu = codec.frame("IMU_TX1")
    data_enc = bytes(enc.encode().data)
    data_imu = bytes(imu.encode().data)
    values = [0.5 * k - 20.0 for k in range(PERIOD)]
    state = [0]

    def encode() -> None:
        k = state[0]
        state[0] = k + 1 if k + 1 < PERIOD else 0
        torque.values.Input_Torque = values[k]
        torque.encode()

    def decode() -> None:
        enc.decode(data_enc)
        imu.decode(data_imu)

    return [("encode", encode), ("decode", decode)]


@pytest.mark.slow
def test_codec_paths_allocate_nothing() -> None:
    for name, fn in _codec_drivers():
        traced = net_blocks(fn, N_FRAMES, warmup=1000)
        assert abs(traced) <= STATE_NOISE_BLOCKS, (name, traced)
        per_call, offenders = numpy_use(fn, 2000, [])
        assert per_call == 0.0, (name, offenders)
