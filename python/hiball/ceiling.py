"""hiball.ceiling — the LED Ceiling (paper §4.2, §4.3).

The ceiling is a set of infrared LEDs in 61 cm panels (4 strips x 8 LEDs, periods 7.6 cm and
15.2 cm) or LED strips, described by a TOML layout file (format: the doc comment of the Rust
``hiball::ceiling::layout`` module, or ``crates/hiball-models/data/example_layout.toml``).

- :class:`Ceiling` — ``Ceiling.unc_default()`` (the built-in L-shaped UNC lab, 3,008 LEDs),
  ``Ceiling.from_file(path)``, ``Ceiling.from_toml(text, name)``, ``Ceiling.rectangle(...)``;
  ``positions()`` (N, 3), ``addresses()`` (N, 3) of (port, panel code, LED),
  ``leds_in_box(min_xy, max_xy)``, ``led_at(port, code, led)`` (the daisy-chain rule),
  ``height_m``, ``panels``, ``len(ceiling)``.
- :class:`PulseGuard` — the software protection of the LED pulse limits (2 A, 200 us, 1:50,
  one LED at a time per port); ``check`` raises :class:`hiball.LimitError`.
- :func:`radiant_intensity_w_per_sr` — the SFH 487 P emitter model.

A malformed layout raises :class:`hiball.ParseError` (a ``ValueError``) whose message starts
with ``file:line:``.
"""

from ._hiball import Ceiling, PulseGuard, led_radiant_intensity_w_per_sr

radiant_intensity_w_per_sr = led_radiant_intensity_w_per_sr

__all__ = ["Ceiling", "PulseGuard", "radiant_intensity_w_per_sr"]
