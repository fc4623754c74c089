"""hiball.cib — the Ceiling-HiBall Interface Board link (paper §4.3).

A framed binary protocol between the host and the CIB (COBS frames with a CRC-32C, sequence
numbers, a window of outstanding requests, retransmission, keep-alive; specified byte by byte in
``docs/cib-protocol.md``), a simulated CIB device that serves a lab over TCP as a process of its
own (``hiball cib-device``), and the host driver, so the tracker runs unchanged against the
in-process simulator or the device. Everything runs in the Rust core.

The product path is :func:`run`: the tracker knows only the built-in lab's description and a
camera model (a bench calibration), starts from nothing and acquires, and nothing scores it —
there is no truth on the far side of a link::

    import threading
    from hiball import cib, lab
    device_lab, _ = lab.build_lab("walk", duration_s=1.0, seed=3)
    device = cib.CibDevice(device_lab, port=0, until_s=0.5)   # serves a copy of the lab
    threading.Thread(target=device.serve, daemon=True).start()
    run = cib.run(f"127.0.0.1:{device.port}", camera_file="cam.json", duration_s=0.5)

:func:`track` is the study path: its tracker is started from a twin lab (its start pose and camera
models), and the twin's truth scores the estimates.
"""

from __future__ import annotations

import json
from typing import Any

import os

from ._hiball import CibDevice, CibHost, cib_track, run_device
from .lab import Lab, run_options, tracker_config
from .types import CibTrackResult, DeviceRunSummary

__all__ = ["CibDevice", "CibHost", "run", "track"]


def run(address: str, tracker: dict[str, Any] | None = None, camera_file: str | os.PathLike[str] | None = None, real_time: bool = False, **options: Any) -> DeviceRunSummary:
    """Run the product loop on the interface board at ``address`` (``HOST:PORT``) for
    ``duration_s`` seconds of device time: one HiBall per ball the board announces, each with
    the camera model of ``camera_file`` (a bench calibration; else the design pinhole), the
    built-in lab's ceiling, a cold start (acquisition). No Lab is needed and nothing is scored.
    ``tracker`` is a (partial) :func:`hiball.lab.tracker_config`, other keyword arguments are
    :func:`hiball.lab.run_options`. Returns the session summary with the ``estimates`` arrays
    (``t_s``, ``ball``, ``position_m``, ``quat_xyzw``, ``kind``, ``locked``, ``position_std_m``)
    and the host's ``link`` counters."""
    cfg = tracker_config(**(tracker or {}))
    opts = run_options(**options)
    path = os.fspath(camera_file) if camera_file is not None else None
    return run_device(f"tcp://{address}", json.dumps(cfg), json.dumps(opts), camera_file=path, real_time=real_time, keep_estimates=True)


def track(the_lab: Lab, host: CibHost, tracker: dict[str, Any] | None = None, **options: Any) -> CibTrackResult:
    """A study: run the closed loop through ``host`` for ``duration_s`` seconds of device time,
    the tracker built from ``the_lab`` exactly as :func:`hiball.lab.simulate` builds it (start
    pose, camera models); ``the_lab`` is never measured, its truth only scores the estimates.
    The product path, with no Lab, is :func:`run`.
    ``tracker`` is a (partial) :func:`hiball.lab.tracker_config`, other keyword arguments are
    :func:`hiball.lab.run_options`. Returns the log arrays and the host's ``link`` counters."""
    cfg = tracker_config(**(tracker or {}))
    opts = run_options(**options)
    return cib_track(the_lab, host, json.dumps(cfg), json.dumps(opts))
