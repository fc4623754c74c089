"""hiball — the UNC HiBall wide-area optical tracker, rebuilt.

A fast Rust core (``hiball._hiball``) with this Python package on top. The sub-modules follow the
paper's parts (Welch et al., Presence 10(1), 2001):

- :mod:`hiball.ball` — the HiBall: 26 views, true optics, the two-part camera model (§4.1, §5.1)
- :mod:`hiball.ceiling` — the LED Ceiling: layouts, addressing, pulse limits, spatial index (§4.2)
- :mod:`hiball.sensor` — the measurement chain: LEPD, noise model, AGC (§5.2, §6.2.1)
- :mod:`hiball.motion` — motion paths: TUM files, preprocessing, placement, built-in paths (§6.2.2)
- :mod:`hiball.lab` — the simulated lab that stands in for the hardware, whole closed-loop runs
  in Rust and the tracker driven one measurement at a time (§5.3, §5.4, §6.2.2)
- :mod:`hiball.metrics` — the error metric, pose errors, noise, LED calibration (§6.1.2, §6.2.2)
- :mod:`hiball.calibrate` — bench-top calibration on a simulated goniometer (§5.1)
- :mod:`hiball.tune` — Powell tuning of the filter's process noise (§6.2.3)
- :mod:`hiball.analysis` — noise analysis of estimate files (§6.1.2)
- :mod:`hiball.probe` — the probe, pivot calibration and the Boeing coupon experiment (§6.1.3)
- :mod:`hiball.report` — the self-contained HTML report (``hiball report``)
- :mod:`hiball.cib` — the Ceiling-HiBall Interface Board protocol: simulated board and host (§4.3)
- :mod:`hiball.record` — MCAP recordings and replay through the filter
- :mod:`hiball.types` — the types of every result (TypedDicts, numpy array aliases), for editors and mypy
- :mod:`hiball.site` — sites: the directory an installation keeps (layout, calibrations, LED database, tuning, options)

Conventions: SI units, world z up, ball z up through the top lens, Hamilton quaternions written
``x y z w`` (w last), transforms named ``world_from_ball``.
"""

from ._hiball import (
    HiballIOError,
    InvalidInputError,
    LimitError,
    ParseError,
    __version__,
)
from . import ball, ceiling, sensor, motion, lab

__all__ = [
    "HiballIOError",
    "InvalidInputError",
    "LimitError",
    "ParseError",
    "__version__",
    "ball",
    "ceiling",
    "sensor",
    "motion",
    "lab",
]
