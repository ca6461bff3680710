"""The controller's stats document (counters, latencies, rejections by name). Not real-time:
called at exit and by the flusher thread (firmware_py/flush.py)."""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np

from etwrv_can.ids import LifeState
from firmware_py.app_config import COL_LATENCY_S

# The first np.percentile imports numpy.ma: here, at import, not in the flush thread while the
# real-time loop runs (firmware_py/flush.py, "warm-up").
np.percentile(np.zeros(2), 50.0)

if TYPE_CHECKING:
    from firmware_py.app import ControllerApp


def app_stats(app: ControllerApp) -> dict[str, Any]:
    """Counters and latencies for the stats file."""
    tr = app.trace()
    lat = tr[:, COL_LATENCY_S] if len(tr) else np.zeros(0)
    lat = lat[np.isfinite(lat)] * 1e6
    return {
        "trigger": app.config.trigger,
        "controller": app.config.controller,
        "backend": app.config.backend,
        "rate_hz": app.config.rate_hz,
        "loop": app.loop.stats.as_dict(),
        "state": LifeState(app.safety.state).name,
        "fault_bits": int(app.safety.fault),
        "cause_bits": int(app.safety.cause),
        "latched_cycle": app.latched_cycle,
        "last_sample_cycle": app.last_sample_cycle,
        "cycles_from_last_sample_to_latched": (
            app.latched_cycle - app.last_sample_cycle if app.latched_cycle >= 0 else None
        ),
        "latency_us": {
            "n": int(lat.size),
            "p50": float(np.percentile(lat, 50)) if lat.size else None,
            "p99": float(np.percentile(lat, 99)) if lat.size else None,
            "max": float(lat.max()) if lat.size else None,
        },
        "imu_rejected": int(app.imu.errors_total),
        "imu_rejections": app.imu.rejections(),
        "imu_timing": app.imu.timing(),
        # Samples a newer one replaced before a cycle read them (informational; each still
        # pulls the tilt filter, firmware_py/control/estimator.py).
        "imu_superseded": int(app.imu.superseded_samples),
        # Samples taken at a cycle's deadline with their TX2 frame but without TX1 or TX3
        # (informational: the x specific force is real; imu_reader.ImuReader.take_partial).
        "imu_partial": int(app.imu.partial_samples),
        "predicted_cycles": int(app.predicted_cycles),
        "implausible": {
            "imu": int(app.imu.implausible),
            **{f"{c.config.side}_{name}": int(getattr(c, name))
               for c in (app.left, app.right)
               for name in ("implausible", "rx_nonfinite", "hb_implausible")},
            **app.predictor.agreement.counts(),
        },
        "rx_errors": int(app.rx_errors),
        "rider_rejections": app.rider.rejections(),
        "tx_errors": int(app.tx_errors + app.left.tx_errors + app.right.tx_errors),
    }
