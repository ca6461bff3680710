"""A run's time series with fixed columns, shared by the in-process and two-process runners.

One row per control cycle. Plant-truth columns come from the plant (or the emulator's truth
frames), ``est_*`` from the controller's estimator, torques are the wheel torques the controller
commanded (N·m, wheel-forward positive), ``fault`` the controller's fault bits
(firmware_py.signals). Yaw values are in the state convention (turning right positive), in the
frame of the heading at release; ``yaw_err_rad = yaw_rad − yaw_ref_rad``.
"""

from __future__ import annotations

import csv
import math
from pathlib import Path

import numpy as np

from plant_emulator.plant import RUN_COLUMNS

COLUMNS: tuple[str, ...] = RUN_COLUMNS
_INDEX = {name: i for i, name in enumerate(COLUMNS)}


class Trace:
    """Growable table of float rows with the fixed COLUMNS (preallocated in chunks)."""

    columns: tuple[str, ...] = COLUMNS

    def __init__(self, capacity: int = 1024) -> None:
        self._data = np.zeros((max(int(capacity), 1), len(COLUMNS)), dtype=float)
        self._n = 0

    def __len__(self) -> int:
        return self._n

    def append(self, row: tuple[float, ...] | list[float]) -> None:
        """Append one row, values in COLUMNS order."""
        if len(row) != len(COLUMNS):
            raise ValueError(f"trace row needs {len(COLUMNS)} values, got {len(row)}")
        if self._n == self._data.shape[0]:
            grown = np.zeros((2 * self._data.shape[0], len(COLUMNS)), dtype=float)
            grown[: self._n] = self._data[: self._n]
            self._data = grown
        self._data[self._n, :] = row
        self._n += 1

    def column(self, name: str) -> np.ndarray:
        """A view of one column (length len(self))."""
        try:
            return self._data[: self._n, _INDEX[name]]
        except KeyError:
            raise KeyError(f"no trace column {name!r} (columns: {', '.join(COLUMNS)})") from None

    def __getitem__(self, name: str) -> np.ndarray:
        return self.column(name)

    @property
    def data(self) -> np.ndarray:
        """All rows as an (n, len(COLUMNS)) array view."""
        return self._data[: self._n]

    @classmethod
    def from_array(cls, data: np.ndarray) -> Trace:
        """Build from an (n, len(COLUMNS)) array."""
        arr = np.asarray(data, dtype=float)
        if arr.ndim != 2 or arr.shape[1] != len(COLUMNS):
            raise ValueError(f"trace array must have shape (n, {len(COLUMNS)}), got {arr.shape}")
        out = cls(capacity=max(arr.shape[0], 1))
        out._data[: arr.shape[0]] = arr
        out._n = arr.shape[0]
        return out

    def write_csv(self, path: str | Path) -> None:
        """Write a header line and one line per row (repr-exact floats, fault as int)."""
        fault_i = _INDEX["fault"]
        with Path(path).open("w", newline="", encoding="utf-8") as fh:
            writer = csv.writer(fh)
            writer.writerow(COLUMNS)
            for row in self._data[: self._n]:
                writer.writerow(
                    [str(int(v)) if i == fault_i else repr(float(v)) for i, v in enumerate(row)]
                )

    @classmethod
    def read_csv(cls, path: str | Path) -> Trace:
        """Read a file written by write_csv (the header must list exactly COLUMNS)."""
        with Path(path).open(newline="", encoding="utf-8") as fh:
            reader = csv.reader(fh)
            header = next(reader, None)
            if header is None or tuple(header) != COLUMNS:
                raise ValueError(f"{path}: header does not match the trace columns {COLUMNS}")
            rows = []
            for lineno, line in enumerate(reader, start=2):
                if len(line) != len(COLUMNS):
                    raise ValueError(f"{path}:{lineno}: expected {len(COLUMNS)} fields")
                values = [float(v) for v in line]
                if not all(math.isfinite(v) or math.isnan(v) for v in values):
                    raise ValueError(f"{path}:{lineno}: invalid number")
                rows.append(values)
        if not rows:
            return cls()
        return cls.from_array(np.array(rows, dtype=float))
