"""The hot paths allocate nothing of ours and create no numpy arrays, proven by measurement.

After a warm-up, control steps of each backend (float, fixed) and 100,000 encode and decode
calls of the codec leave exactly zero net blocks allocated by the project's own code
(tracemalloc snapshots filtered to the project's files, etwrv.bench.alloc.net_blocks: the
step's numeric state values, replaced every cycle, are told apart from growth). A per-call
object would leave one block per call. Tracing is dear (100,000 float steps took 215 s in a
loaded full run of 2026-12-16; the fixed-point backend, which allocates a Python int per
operation, takes ~20x that per step), so here each backend is traced over TRACED_STEPS
(10,000); ETWRV_ALLOC_FULL=1 traces 100,000 (.ci/run's allocation tier does, for both backends,
in the background at nice 19; the test ID names the count). Both backends
also run 100,000 steps under the untraced probe, the
interpreter's whole block count (sys.getallocatedblocks), which stays within a few blocks
whatever the number of steps. A profile hook and an object-graph walk show that no numpy array
is created per step. The inputs vary every cycle (a 97-sample loop of sensor values, commands
switching) so that the adaptive paths, the dead zone and the saturation branches all run.
"""

from __future__ import annotations

import importlib.machinery
import os
from collections.abc import Callable

import pytest

from etwrv.bench.alloc import STATE_NOISE_BLOCKS, net_blocks, numpy_use, process_blocks
from etwrv.bench.suite import step_driver
from etwrv_can.codec import Codec
from firmware_py.control import fwnn
from firmware_py.control.config import ControlConfig
from firmware_py.fixed.select import BACKENDS, make_control_step
from firmware_py.signals import Commands, Measurements, TorqueOutput

N_STEPS = 100_000
N_FRAMES = 100_000
_FULL = os.environ.get("ETWRV_ALLOC_FULL") == "1"
TRACED_STEPS = {b: N_STEPS if _FULL else 10_000 for b in BACKENDS}
PERIOD = 97


# tracemalloc attributes a block to the innermost Python frame. Code compiled by mypyc
# (tools/build-native) has no frames, so its blocks land on the caller, and its objects have no
# __slots__ for the state walk: the project-code attribution proves the source, which the
# compiled modules are generated from (tests/test_native.py: bit-identical runs). The
# interpreter's whole block count below holds for either build.
COMPILED = isinstance(fwnn.__loader__, importlib.machinery.ExtensionFileLoader)


def _driver(backend: str) -> tuple[Callable[[], None], Callable[[], None], list[object]]:
    """One step on the next row of etwrv.bench.suite's varying input stream, a rewind, the roots."""
    one, rewind, roots = step_driver(make_control_step(ControlConfig(), "fwnn", backend))
    assert isinstance(roots[1], Measurements) and isinstance(roots[2], Commands)
    assert isinstance(roots[3], TorqueOutput)
    return one, rewind, roots


@pytest.mark.slow
@pytest.mark.parametrize(("backend", "steps"), list(TRACED_STEPS.items()),
                         ids=[f"{b}-{n}steps" for b, n in TRACED_STEPS.items()])
@pytest.mark.skipif(COMPILED, reason="compiled build: tracemalloc cannot attribute its blocks")
def test_control_step_allocates_nothing_of_ours(backend: str, steps: int) -> None:
    one, rewind, roots = _driver(backend)
    calls = [0]

    def counted() -> None:
        calls[0] += 1
        one()

    traced = net_blocks(counted, steps, warmup=500, reset=rewind, roots=roots)
    assert traced == 0
    assert calls[0] == steps + 2 * 500  # the count the test ID names, warm-ups included


@pytest.mark.slow
@pytest.mark.parametrize("backend", BACKENDS)
def test_control_step_leaves_the_interpreter_block_count_flat(backend: str) -> None:
    one, rewind, roots = _driver(backend)
    calls = [0]

    def counted() -> None:
        calls[0] += 1
        one()

    whole = process_blocks(counted, N_STEPS, warmup=500, reset=rewind)
    assert abs(whole) <= STATE_NOISE_BLOCKS, whole
    assert calls[0] == N_STEPS + 2 * 500
    step = roots[0]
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

    from etwrv_can.busload import bus_load
    from firmware_py.loop import LoopStats  # never compiled: its frames are traced in any build

    kept: list[object] = []
    n = 200
    stats = LoopStats()
    assert net_blocks(lambda: kept.append(stats.as_dict()), n, warmup=0) >= n  # a new dict
    assert process_blocks(lambda: kept.append([0.5]), n, warmup=0) >= n
    transient: list[object] = []
    assert net_blocks(lambda: transient.append([1, 2]), n, warmup=0) == 0  # not project code
    # A state that grows by one project-made number per call is a leak, not state churn.
    state: list[float] = []
    # (a rate of len + 1 Hz: a rate of 0 gives a load of 0.0, which may be a shared constant)
    grow = lambda: state.append(bus_load([(len(state) + 1, 8)], 1e6))  # noqa: E731  # a new float
    # A float taken from CPython's float free list (at most 100 floats) is no new block, so a
    # leak of floats is seen as at least n - 100 blocks (seen once: 199 of 200, test order).
    assert net_blocks(grow, 2 * n, warmup=0, roots=[state]) >= 2 * n - 100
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
        assert traced == 0, (name, traced)
        per_call, offenders = numpy_use(fn, 2000, [])
        assert per_call == 0.0, (name, offenders)
