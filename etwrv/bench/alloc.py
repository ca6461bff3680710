"""Allocation and numpy-use probes for the hot paths: a test instrument. tests/test_allocation.py
proves with it that the hot paths allocate nothing; the benchmark suite (etwrv.bench.suite)
reports the same count as ``allocations_per_step``. Nothing at run time uses it.

``net_blocks(fn, n)``: runs ``fn()`` n times under tracemalloc (after a warm-up) and returns the
net number of memory blocks still allocated afterwards whose allocating frame lies in the
project's packages (firmware_py, etwrv_can, etwrv, plant_emulator). A hot path that keeps
creating objects of ours (a list, a dict, a message per call) leaves at least one block per
call, n in all; an allocation-free one leaves exactly 0 (given ``roots``, the objects holding
its state: see net_blocks). Temporary ints and floats are freed within the call and cancel out.
``process_blocks(fn, n)`` is the same count for the whole interpreter without tracing (cheap
enough for 10^5 calls of the slow fixed-point backend), within ``STATE_NOISE_BLOCKS``.

``numpy_use(fn, n, roots)`` proves that no numpy array is created per call, in three parts:
(1) a profile hook over n calls sees no Python frame executed in numpy's package and no C
function of a numpy module called; (2) no executed code object of ours names a global that is
the numpy module (so no ``np.something`` can run, ufuncs included, which the profiler would not
see); (3) no numpy object (ndarray or numpy scalar) is reachable from ``roots`` (the step,
its inputs and outputs), so no operator can produce an array either. It returns the number of
numpy calls and frames seen divided by n (0.0 when clean) and the offending names.
"""

from __future__ import annotations

import gc
import sys
import tracemalloc
import types
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any, TypeVar

import numpy as np

ROOT = Path(__file__).resolve().parents[2]  # the folder holding the packages (etwrv/bench/alloc.py)
PROJECT_PACKAGES = ("firmware_py", "etwrv_can", "etwrv", "plant_emulator")
_NUMPY_DIR = str(Path(np.__file__).resolve().parent)
_T = TypeVar("_T")


def project_filters() -> list[tracemalloc.Filter]:
    """tracemalloc filters selecting allocations made by the project's own files, this probe
    excluded (its free-list filler and its walks over the state are not the hot path)."""
    return [*(tracemalloc.Filter(True, str(ROOT / pkg / "*")) for pkg in PROJECT_PACKAGES),
            tracemalloc.Filter(False, __file__)]


# How far the whole interpreter's block count (process_blocks) strays from 0 over any number
# of calls of an allocation-free hot path: interpreter-internal caches and the probe's own
# counters, a few blocks that do not grow with the number of calls (seen: 1-2). A hot path
# that keeps one object per call leaves n blocks; the tests use n = 10^5. (The traced probe,
# net_blocks, needs no such margin: it is exactly 0.)
STATE_NOISE_BLOCKS = 32


def process_blocks(fn: Callable[[], Any], n: int, warmup: int = 1000,
                   reset: Callable[[], Any] | None = None) -> int:
    """Net change of the interpreter's allocated blocks (sys.getallocatedblocks) over n calls:
    cheap (no tracing), whole process. With ``reset`` both counts are taken after reset + the
    same warm-up (the same state values, as in net_blocks); free-list entries count as
    allocated, so the float free list is filled to its limit before each count."""
    before, after = _counts_around(fn, n, warmup, reset, sys.getallocatedblocks)
    return after - before


def _counts_around(fn: Callable[[], Any], n: int, warmup: int, reset: Callable[[], Any] | None,
                   count: Callable[[], _T]) -> tuple[_T, _T]:
    """(``count()`` after [reset and] ``warmup`` calls, ``count()`` after n more calls [and,
    with ``reset``, the same reset and warm-up, so that both counts see the same state]), the
    float free list refilled before each count."""
    if reset is not None:
        reset()
    for _ in range(warmup):
        fn()
    _flush_free_lists()
    before = count()
    for _ in range(n):
        fn()
    if reset is not None:
        reset()
        for _ in range(warmup):
            fn()
    _flush_free_lists()
    return before, count()


_FLUSH = 256  # more than CPython's float free list holds (100)


def _flush_free_lists() -> None:
    """Push the float free list's entries out of the project's attribution.

    A freed float goes to a free list and stays "allocated" for tracemalloc under the line
    that first created it, so which floats of ours sit there at snapshot time is noise of up to
    100 blocks. Creating more floats than the list holds here (the fresh ones are attributed
    to this file, which the filters exclude) and freeing them newest first refills the list
    with floats of this file and returns the reused ones to the allocator.
    """
    for _ in range(2):  # the second pass also replaces the first pass's reused temporary
        junk = [float(i) + 0.5 for i in range(_FLUSH)]
        del junk
    gc.collect()


def _in_project(filename: str) -> bool:
    return filename != __file__ and any(filename.startswith(p) for p in _PROJECT_PREFIXES)


_PROJECT_PREFIXES = tuple(str(ROOT / pkg) + "/" for pkg in PROJECT_PACKAGES)


def _state_value_blocks(roots: Iterable[Any]) -> tuple[int, int]:
    """(how many of the distinct int/float objects held by ``roots`` were allocated by project
    code, how many numeric slots ``roots`` hold): the step's numeric state, whose values are
    replaced (not added to) every cycle."""
    _, slots, values = _walk(roots)
    count = 0
    for value in values.values():
        tb = tracemalloc.get_object_traceback(value)
        if tb is not None and any(_in_project(frame.filename) for frame in tb):
            count += 1
    return count, slots


def net_blocks(fn: Callable[[], Any], n: int, warmup: int = 1000,
               reset: Callable[[], Any] | None = None, roots: Iterable[Any] = ()) -> int:
    """Net blocks allocated by project code over n calls of fn (0 for an allocation-free fn).

    Each snapshot counts the live blocks allocated by the project's files, minus the numeric
    state values reachable from ``roots`` (the step, its inputs and outputs): a state value
    replaced by a new float is no growth, but whether the new float came fresh from the
    allocator (a project block) or from CPython's float free list (a block first allocated
    elsewhere) varies, and that alone moved the count by up to ~30 either way. The float free
    list itself is refilled with floats of this file before each snapshot. With ``reset``
    (back to the initial state, the input stream rewound) the second snapshot is taken after
    reset + the same warm-up, so both see the same state. The correction applies only while the
    state holds as many numeric slots as before (a state that grows by a value per call is a
    leak and counts in full). A hot path that keeps one object per call leaves n blocks."""
    roots = list(roots)
    filters = project_filters()

    def count() -> tuple[int, int, int]:
        blocks = _count(tracemalloc.take_snapshot().filter_traces(filters))
        return (blocks, *_state_value_blocks(roots))

    was_tracing = tracemalloc.is_tracing()
    if not was_tracing:
        tracemalloc.start(1)
    try:
        (before, state_before, slots_before), (after, state_after, slots_after) = (
            _counts_around(fn, n, warmup, reset, count))
    finally:
        if not was_tracing:
            tracemalloc.stop()
    if slots_after != slots_before:
        return after - before  # the state itself grew: no correction, every new value counts
    return (after - state_after) - (before - state_before)


def _count(snapshot: tracemalloc.Snapshot) -> int:
    return sum(stat.count for stat in snapshot.statistics("filename"))


def _numpy_globals(frame: types.FrameType) -> list[str]:
    g = frame.f_globals
    bad = []
    for name in frame.f_code.co_names:
        value = g.get(name)
        if isinstance(value, types.ModuleType) and value.__name__.split(".")[0] == "numpy":
            bad.append(f"{frame.f_code.co_filename}:{frame.f_code.co_name} uses {name}")
    return bad


def _walk(roots: Iterable[Any], limit: int = 100000
          ) -> tuple[list[str], int, dict[int, object]]:
    """(paths of numpy objects, count of int/float values, the distinct int/float objects by
    id) reachable from roots."""
    seen: set[int] = set()
    stack = [(r, type(r).__name__) for r in roots]
    found: list[str] = []
    numbers = 0
    values: dict[int, object] = {}
    while stack and len(seen) < limit:
        obj, path = stack.pop()
        if isinstance(obj, int | float):
            numbers += 1
            values[id(obj)] = obj
            continue
        if id(obj) in seen or isinstance(obj, type | types.ModuleType | types.FunctionType):
            continue
        seen.add(id(obj))
        if isinstance(obj, np.ndarray | np.generic):
            found.append(path)
            continue
        if isinstance(obj, list | tuple | set | frozenset):
            stack.extend((v, f"{path}[]") for v in obj)
        elif isinstance(obj, dict):
            stack.extend((v, f"{path}.{k}") for k, v in obj.items())
        else:
            d = getattr(obj, "__dict__", None)
            if isinstance(d, dict):
                stack.extend((v, f"{path}.{k}") for k, v in d.items())
            for cls in type(obj).__mro__:
                for slot in getattr(cls, "__slots__", ()):
                    if isinstance(slot, str) and hasattr(obj, slot):
                        stack.append((getattr(obj, slot), f"{path}.{slot}"))
    return found, numbers, values


def _reachable_numpy(roots: Iterable[Any]) -> list[str]:
    return _walk(roots)[0]


def numpy_use(fn: Callable[[], Any], n: int, roots: Iterable[Any]) -> tuple[float, list[str]]:
    """(numpy calls per call of fn, offending names); (0.0, []) when fn cannot touch numpy."""
    hits: list[str] = []
    checked: set[Any] = set()

    def hook(frame: types.FrameType, event: str, arg: Any) -> None:
        if event == "call":
            code = frame.f_code
            if code.co_filename.startswith(_NUMPY_DIR):
                hits.append(f"numpy frame {code.co_name}")
            elif code not in checked:
                checked.add(code)
                hits.extend(_numpy_globals(frame))
        elif event == "c_call":
            module = getattr(arg, "__module__", None) or ""
            owner = getattr(arg, "__self__", None)
            if module.split(".")[0] == "numpy" or isinstance(owner, np.ndarray | np.generic):
                hits.append(f"numpy C call {getattr(arg, '__name__', arg)!r}")

    roots = list(roots)
    hits.extend(f"numpy object reachable: {p}" for p in _reachable_numpy(roots))
    sys.setprofile(hook)
    try:
        for _ in range(n):
            fn()
    finally:
        sys.setprofile(None)
    hits.extend(f"numpy object reachable after: {p}" for p in _reachable_numpy(roots))
    return len(hits) / n, sorted(set(hits))[:20]
