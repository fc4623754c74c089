"""The live viewer in headless Chromium: ``hiball serve`` runs as a process of its own, a browser
loads its page, and the test checks from the page's state that poses are drawn and that the last
one drawn is one the server sent (a WebSocket client of the test's own records every message),
and from a screenshot that the drawing is not blank and shows the ball.

Chromium comes from Debian's package (``scripts/test`` installs it when missing and it can); the
test is skipped, saying why, only if no browser is installed."""

from __future__ import annotations

import io
import json
import re
import signal
import subprocess
import sys
import threading
import time

import pytest

from webtools import Browser, WsClient, find_chromium

SERVE = [sys.executable, "-c", "import sys; from hiball import cli; sys.exit(cli.main(sys.argv[1:]))", "serve"]


def start_serve(*args: str) -> tuple[subprocess.Popen[str], int, int, str]:
    proc = subprocess.Popen([*SERVE, *args], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    assert proc.stderr is not None
    line = proc.stderr.readline()  # the start-up line names both ports
    m = re.search(r"@127\.0\.0\.1:(\d+) .*viewer http://127\.0\.0\.1:(\d+)/", line)
    if not m:
        proc.kill()
        raise AssertionError(f"no start-up line with the ports: {line!r} {proc.stderr.read()}")
    return proc, int(m.group(1)), int(m.group(2)), line


def stop_serve(proc: subprocess.Popen[str]) -> dict:
    proc.send_signal(signal.SIGINT)  # Ctrl-C: stops cleanly and prints the summary
    out, err = proc.communicate(timeout=30)
    assert proc.returncode == 0, err
    return json.loads(out)


class Recorder(threading.Thread):
    """Every message one WebSocket client receives, pose messages by (ball, sent)."""

    def __init__(self, port: int) -> None:
        super().__init__(daemon=True)
        self.client = WsClient("127.0.0.1", port)
        self.hello: dict | None = None
        self.poses: dict[tuple[int, int], dict] = {}
        self.counts: dict[str, int] = {}

    def run(self) -> None:
        try:
            while (m := self.client.message()) is not None:
                self.counts[m["type"]] = self.counts.get(m["type"], 0) + 1
                if m["type"] == "hello":
                    self.hello = m
                elif m["type"] == "pose":
                    self.poses[(m["ball"], m["sent"])] = m
        except (OSError, ConnectionError, ValueError):
            pass


def test_viewer_draws_the_poses_the_server_sends(tmp_path):
    chromium = find_chromium()
    if chromium is None:
        pytest.skip("chromium is not installed (scripts/test installs it with apt-get when run as root)")
    from PIL import Image

    proc, _, http_port, line = start_serve("--path", "head=slow,hand=stationary", "--duration", "60", "--vrpn-port", "0", "--http-port", "0", "--json")
    assert "sensor 0 = head (slow), sensor 1 = hand (stationary)" in line
    browser = None
    try:
        rec = Recorder(http_port)
        rec.start()
        browser = Browser(chromium, 1280, 800)
        browser.goto(f"http://127.0.0.1:{http_port}/")
        state: dict = {}
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline:
            state = json.loads(browser.evaluate("JSON.stringify(window.hiballState || {})"))
            if state.get("posesDrawn", 0) > 120 and len(state.get("balls", {})) == 2 and state.get("ledUpdates", 0) >= 1:
                break
            time.sleep(0.25)
        png = browser.screenshot()
        dataset = browser.evaluate("JSON.stringify(Object.assign({}, document.getElementById('hiball-state').dataset))")
    finally:
        if browser is not None:
            browser.close()
        summary = stop_serve(proc)

    # The page's state: connected, poses drawn, both balls named as the server said.
    assert state["connected"] is True
    assert state["posesDrawn"] > 120, state.get("posesDrawn")
    assert state["framesDrawn"] >= state["posesDrawn"] // 2
    assert state["hello"]["leds"] == 3008 and [b["name"] for b in state["hello"]["balls"]] == ["head", "hand"]
    assert state["ledUpdates"] >= 1 and state["errors"] == []
    # The last pose drawn is one the server sent, to the digit (the recorder got the same stream).
    last = state["lastPose"]
    sent = rec.poses.get((last["ball"], last["sent"]))
    assert sent is not None, f"pose {last} was never sent; the recorder has {len(rec.poses)}"
    assert last["t_s"] == sent["t_s"] and last["position_m"] == sent["position_m"] and last["quat_xyzw"] == sent["quat_xyzw"]
    assert last["locked"] and sent["truth"]["error_mm"] < 20.0, sent
    # The same through the DOM element's data attributes.
    data = json.loads(dataset)
    assert data["connected"] == "true" and int(data["posesDrawn"]) > 0
    assert json.loads(data["lastPose"])["ball"] in (0, 1)

    # The screenshot: 1280x800, not blank, with the ceiling's LEDs and the balls' colours in it.
    (tmp_path / "viewer.png").write_bytes(png)
    img = Image.open(io.BytesIO(png)).convert("RGB")
    assert img.size == (1280, 800)
    scene = img.crop((0, 60, 880, 800))  # the 3-D view, left of the side panel
    raw = scene.tobytes()
    pixels = [tuple(raw[i : i + 3]) for i in range(0, len(raw), 3)]
    background = (0x10, 0x14, 0x1A)
    drawn = sum(1 for p in pixels if max(abs(a - b) for a, b in zip(p, background)) > 24)
    assert drawn > 0.01 * len(pixels), f"only {drawn} of {len(pixels)} pixels drawn"
    assert len(set(pixels)) > 100, "a drawing has many colours"

    def near(rgb: tuple[int, int, int], tol: int = 40) -> int:
        return sum(1 for p in pixels if max(abs(a - b) for a, b in zip(p, rgb)) <= tol)

    assert near((0xFF, 0xB3, 0x47)) > 20, "the head ball (orange) is drawn"
    assert near((0x6E, 0xC6, 0xFF)) > 20, "the hand ball (blue) is drawn"

    # The server stopped cleanly on Ctrl-C with both viewers counted.
    assert summary["stopped"] is True and summary["published"] > 1000
    assert summary["web"]["ws_clients_total"] >= 2 and summary["web"]["ws_clients_dropped"] == 0
    assert rec.counts.get("hello") == 1 and rec.counts.get("pose", 0) > 100


def test_serve_refuses_foreign_origins_unless_allowed() -> None:
    """A page of another site must not read the feed (cross-site WebSocket hijacking): refused
    with 403 unless named with --allow-origin; the viewer's own origin and non-browser clients
    (no Origin) are served."""
    proc, _, http_port, _ = start_serve("--duration", "30", "--vrpn-port", "0", "--http-port", "0", "--allow-origin", "http://dash.lab:3000", "--json")
    try:
        with pytest.raises(ConnectionError, match="403"):
            WsClient("127.0.0.1", http_port, origin="http://evil.example")
        for origin in (None, f"http://127.0.0.1:{http_port}", "http://dash.lab:3000"):
            c = WsClient("127.0.0.1", http_port, origin=origin)
            assert c.message() is not None, origin
            c.close()
    finally:
        summary = stop_serve(proc)
    assert summary["web"]["refused_origin"] == 1
