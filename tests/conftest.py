"""Test-session set-up shared by every test module."""

from __future__ import annotations

import signal

# A test suite started as a background job of a non-interactive shell (`scripts/test &`, some CI
# runners) inherits SIGINT ignored, and every process it starts would ignore it too — the Ctrl-C
# tests would then wait out their timeouts. Handled here (not ignored), SIGINT is back to its
# default in every child the tests start, as in a terminal.
if signal.getsignal(signal.SIGINT) == signal.SIG_IGN:
    signal.signal(signal.SIGINT, signal.default_int_handler)
