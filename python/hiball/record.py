"""Recordings of tracking sessions (MCAP) and their replay.

``hiball serve --record FILE.mcap`` writes every measurement the hardware returned (request,
raw counts, centroid and variance), every estimate, periodic LED-database snapshots and the run
metadata (tracker configuration and tuning, sensor parameters, the ceiling, each ball's camera
model and start), in zstd-compressed chunks: measurements and estimates as protobuf columns
(``hiball.Steps`` on ``/hiball/steps``; ``crates/hiball-io/proto/hiball/recording.proto``, the
file carries its descriptor; every measurement bit for bit, the estimates in single precision
beside a digest of their full-precision values, which replay checks), metadata
and LED snapshots as JSON with JSON Schemas, and Foxglove's well-known schemas for each ball's
pose (``/tf``, ``/hiball/ballN/pose``), its σ and lock (``/hiball/ballN/status``) and the LEDs by
autocalibration confidence (``/hiball/led_scene``), so any MCAP tool and the Foxglove app read
it. Older recordings (format version 2, a protobuf message per measurement and estimate, and
version 1, all JSON) are still read. :func:`replay` re-runs the filter on the recorded measurements: with the recorded tuning
the estimates come out bit for bit the same; with another (``tuning=``, a tuning-file fragment
as :func:`hiball.tune.load_tuning` returns, applied over the recorded configuration) the report
gives the position and orientation RMS against the recording.

Example::

    from hiball import record
    rec = record.read("session.mcap")
    report = record.replay("session.mcap", tuning="tuning.json")
    print(report["position_rms_m"], report["orientation_rms_rad"])
"""

from __future__ import annotations

import json
import os
from typing import Any, cast

from ._hiball import read_recording, replay_recording
from .types import Recording, ReplayReport

__all__ = ["read", "read_recording", "replay", "replay_recording", "tracker_config_with"]


def read(path: str | os.PathLike[str], allow_truncated: bool = False) -> Recording:
    """The recording at ``path`` (see :func:`hiball._hiball.read_recording`), with its
    ``metadata`` parsed into a dict."""
    rec: dict[str, Any] = dict(read_recording(os.fspath(path), allow_truncated))
    rec["metadata"] = json.loads(rec["metadata"])
    return cast(Recording, rec)


def tracker_config_with(recorded: dict[str, Any], tuning: dict[str, Any]) -> dict[str, Any]:
    """The recorded tracker configuration with a tuning fragment applied over it; unknown keys
    are refused with their name."""
    from .lab import _merge

    return _merge(recorded, tuning, "tuning")


def replay(
    path: str | os.PathLike[str],
    tuning: dict[str, Any] | str | os.PathLike[str] | None = None,
    allow_truncated: bool = True,
) -> ReplayReport:
    """Replay the recording at ``path`` through the filter, with its own configuration or with
    ``tuning`` (a fragment, or a tuning file) applied over it, and compare the estimates."""
    path = os.fspath(path)
    config_json = None
    if tuning is not None:
        if not isinstance(tuning, dict):
            from .tune import load_tuning

            tuning = load_tuning(tuning)
        recorded = read(path, allow_truncated=allow_truncated)["metadata"]["tracker"]
        config_json = json.dumps(tracker_config_with(recorded, tuning))
    return replay_recording(path, config_json, allow_truncated)
