"""hiball.cib — the Ceiling-HiBall Interface Board link (paper §4.3).

A framed binary protocol between the host and the CIB (COBS frames with a CRC-32C, sequence
numbers, a window of outstanding requests, retransmission, keep-alive; specified byte by byte in
``docs/cib-protocol.md``), a simulated CIB device that serves a lab over TCP as a process of its
own (``hiball cib-device``), and the host driver, so the tracker runs unchanged against the
in-process simulator or the device. Everything runs in the Rust core.

Example::

    import threading
    from hiball import cib, lab
    device_lab, _ = lab.build_lab("walk", duration_s=1.0, seed=3)
    device = cib.CibDevice(device_lab, port=0, until_s=0.5)   # serves a copy of the lab
    threading.Thread(target=device.serve, daemon=True).start()
    twin, _ = lab.build_lab("walk", duration_s=1.0, seed=3)   # only scores and starts the tracker
    host = cib.CibHost(f"127.0.0.1:{device.port}", twin.ceiling)
    run = cib.track(twin, host, duration_s=0.2)
    # the same estimates, bit for bit, as lab.simulate(twin, duration_s=0.2)
"""

from __future__ import annotations

import json
from typing import Any

from ._hiball import CibDevice, CibHost, cib_track
from .lab import Lab, run_options, tracker_config
from .types import CibTrackResult

__all__ = ["CibDevice", "CibHost", "track"]


def track(the_lab: Lab, host: CibHost, tracker: dict[str, Any] | None = None, **options: Any) -> CibTrackResult:
    """Run the closed loop through ``host`` for ``duration_s`` seconds of device time, the
    tracker built from ``the_lab`` exactly as :func:`hiball.lab.simulate` builds it (start pose,
    camera models); ``the_lab`` is never measured, its truth only scores the estimates.
    ``tracker`` is a (partial) :func:`hiball.lab.tracker_config`, other keyword arguments are
    :func:`hiball.lab.run_options`. Returns the log arrays and the host's ``link`` counters."""
    cfg = tracker_config(**(tracker or {}))
    opts = run_options(**options)
    return cib_track(the_lab, host, json.dumps(cfg), json.dumps(opts))
