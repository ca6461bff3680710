"""Stats and trace written while the controller runs, by a thread, so that a crash or SIGKILL
keeps the record up to the last flush (every ``interval_s``, 1 s by default).

The cycle allocates nothing for this: the trace rows are already in the application's
preallocated blocks, and the thread reads the rows the cycle has finished (row index below
the write index) and appends them to the CSV; the stats JSON is rewritten whole through a
temporary file and ``os.replace`` (a reader never sees half a file). The thread takes the GIL
for about a millisecond per flush. An error in the thread is logged once and the thread goes
on; it never touches the bus.
"""

from __future__ import annotations

import io
import json
import logging
import os
import threading
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from firmware_py.app import ControllerApp

LOG = logging.getLogger(__name__)
# While the flush thread runs: how long it may hold the GIL before the cycle gets it.
GIL_SWITCH_INTERVAL_S = 0.0005


class Flusher:
    """Writes ``app.stats()`` and the new trace rows every ``interval_s`` (see the module)."""

    def __init__(self, app: ControllerApp, stats_path: Path | None, trace_path: Path | None,
                 interval_s: float) -> None:
        self.app = app
        self.stats_path = stats_path
        self.trace_path = trace_path
        self.interval_s = interval_s
        self.rows_written = 0
        self.flushes = 0
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._error_logged = False
        self._lock = threading.Lock()

    def start(self) -> None:
        """Write the trace header and flush once (the warm-up), then flush every interval in a
        daemon thread.

        The warm-up runs every path of a flush before the real-time loop does: the first
        flush imported modules (numpy.ma for the percentiles) and compiled patterns, 10-45 ms
        with the GIL held, and every real-time run's longest cycle gap before a fault was
        there, 1 s in (9-26 ms on an idle host). In the loop the thread then holds the GIL
        for at most ``GIL_SWITCH_INTERVAL_S`` at a time (the interpreter's switch interval,
        set by ControllerApp.run while the thread runs), not CPython's default 5 ms."""
        from firmware_py.app_config import TRACE_COLUMNS

        if self.trace_path is not None:
            self.trace_path.write_text(",".join(TRACE_COLUMNS) + "\n", encoding="utf-8")
        np.savetxt(io.StringIO(), np.zeros((1, len(TRACE_COLUMNS))), delimiter=",",
                   fmt="%.17g")
        self.flush()
        self._thread = threading.Thread(target=self._run, name="etwrv-flush", daemon=True)
        self._thread.start()

    def stop(self) -> None:
        """Stop the thread and flush once more (everything recorded so far)."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5.0)
        self.flush()

    def _run(self) -> None:
        while not self._stop.wait(self.interval_s):
            self.flush()

    def flush(self) -> None:
        """Append the finished trace rows and rewrite the stats file (never raises)."""
        with self._lock:
            try:
                if self.trace_path is not None:
                    self._append_rows(self.trace_path)
                if self.stats_path is not None:
                    tmp = self.stats_path.with_name(self.stats_path.name + ".tmp")
                    tmp.write_text(json.dumps(self.app.stats(), indent=1), encoding="utf-8")
                    os.replace(tmp, self.stats_path)
                self.flushes += 1
            except Exception as exc:  # a full disk must not stop the controller
                if not self._error_logged:
                    self._error_logged = True
                    LOG.error("flushing stats/trace failed (going on): %s", exc)

    def _append_rows(self, path: Path) -> None:
        app = self.app
        while True:  # a consistent (blocks, row) pair: the cycle may start a new block
            blocks = list(app._blocks)
            row = app._row
            if len(app._blocks) == len(blocks):
                break
        chunk = blocks[0].shape[0]
        total = (len(blocks) - 1) * chunk + row
        start = self.rows_written
        if total <= start:
            return
        with path.open("a", encoding="utf-8") as fh:
            for b in range(start // chunk, len(blocks)):
                lo = max(start - b * chunk, 0)
                hi = min(total - b * chunk, chunk)
                if hi > lo:
                    np.savetxt(fh, blocks[b][lo:hi], delimiter=",", fmt="%.17g")
        self.rows_written = total
