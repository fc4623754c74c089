"""``hiball serve``: real-time tracking published over VRPN and the viewer's WebSocket on loopback."""

import json
import socket
import threading
import time

import pytest

from hiball import cli, lab
from hiball._hiball import VrpnServer, WebServer, serve_simulation
from hiball.commands.serve import parse_balls
from webtools import WsClient


def test_serve_publishes_to_a_tcp_client():
    the_lab, _ = lab.build_lab("slow", duration_s=1.0, seed=2)
    server = VrpnServer("127.0.0.1", 0)
    port = server.port
    assert port > 0
    out: dict = {}

    def run():
        out["summary"] = serve_simulation(the_lab, server, None, json.dumps(lab.run_options(duration_s=1.0)))

    t = threading.Thread(target=run)
    t.start()
    # a tcp:// client: exchange cookies (the server's own bytes, log mode 0), then read
    with socket.create_connection(("127.0.0.1", port), timeout=5) as c:
        cookie = b""
        while len(cookie) < 24:
            cookie += c.recv(24 - len(cookie))
        assert cookie.startswith(b"vrpn: ver. 07.")
        c.sendall(cookie)
        got = b""
        deadline = time.time() + 3
        while time.time() < deadline and len(got) < 20_000:
            try:
                chunk = c.recv(65536)
            except socket.timeout:
                break
            if not chunk:
                break
            got += chunk
    t.join(timeout=10)
    s = out["summary"]
    assert s["published"] > 1000, s  # > 1,000 estimates in ~1 s of real time
    assert s["sim_duration_s"] == pytest.approx(1.0, abs=0.01)
    assert b"vrpn_Tracker Pos_Quat" in got  # the type description, then reports
    assert len(got) > 10_000
    stats = server.stats()
    assert stats["clients_total"] == 1 and stats["clients_dropped"] == 0
    server.shutdown()


def test_serve_command_reports(capsys):
    assert cli.main(["serve", "--path", "stationary", "--duration", "1.0", "--vrpn-port", "0", "--http-port", "0", "--json"]) == 0
    captured = capsys.readouterr()
    s = json.loads(captured.out)
    assert s["published"] > 300 and s["vrpn_port"] > 0 and s["http_port"] > 0
    assert s["stopped"] is False and s["balls"] == [{"sensor": 0, "name": "ball0", "path": "stationary"}]
    assert "VRPN Tracker0@127.0.0.1:" in captured.err
    assert f"viewer http://127.0.0.1:{s['http_port']}/" in captured.err


def test_serve_without_viewer_and_several_balls(capsys):
    args = ["serve", "--path", "stationary", "--balls", "3", "--duration", "0.2", "--vrpn-port", "0", "--no-viewer", "--json"]
    assert cli.main(args) == 0
    captured = capsys.readouterr()
    s = json.loads(captured.out)
    assert "web" not in s and "viewer" not in captured.err
    assert [b["name"] for b in s["balls"]] == ["ball0", "ball1", "ball2"]
    assert "sensor 2 = ball2 (stationary)" in captured.err


def test_ball_flags():
    assert parse_balls("walk", None) == [("ball0", "walk")]
    assert parse_balls("head=walk,hand=vigorous", None) == [("head", "walk"), ("hand", "vigorous")]
    assert parse_balls("head=walk", 2) == [("head0", "walk"), ("head1", "walk")]
    for bad, what in [
        ("head=walk,head=slow", "used twice"),
        ("9=walk", "ball name"),
        ("walk,,slow", "empty item"),
        ("a=walk,b=walk,c=walk,d=walk,e=walk", "1 to 4"),
        ("head=", "no path"),
    ]:
        with pytest.raises(ValueError, match=what):
            parse_balls(bad, None)
    with pytest.raises(ValueError, match="--balls 3 but --path lists 2"):
        parse_balls("a=walk,b=slow", 3)


def test_bad_ball_flags_are_clear_errors(capsys):
    assert cli.main(["serve", "--path", "head=walk,head=slow", "--vrpn-port", "0", "--http-port", "0"]) == 2
    assert "head used twice" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        cli.main(["serve", "--balls", "5"])
    assert cli.main(["serve", "--path", "head=no-such-file.tum", "--vrpn-port", "0", "--http-port", "0"]) == 2
    assert "no-such-file.tum: no such motion file" in capsys.readouterr().err


def test_two_balls_feed_the_viewer_websocket():
    the_lab, _ = lab.build_lab(["stationary", "slow"], duration_s=2.0, seed=3)
    server = VrpnServer("127.0.0.1", 0)
    web = WebServer("127.0.0.1", 0)
    assert web.url == f"http://127.0.0.1:{web.port}/"
    out: dict = {}
    started = threading.Event()

    def run():
        started.wait(10)
        out["summary"] = serve_simulation(
            the_lab, server, None, json.dumps(lab.run_options(duration_s=2.0)), web=web, ball_names=["head", "hand"], display_rate_hz=30.0
        )

    t = threading.Thread(target=run)
    t.start()
    client = WsClient("127.0.0.1", web.port)
    started.set()
    messages = []
    while (m := client.message()) is not None:
        messages.append(m)
        if m["type"] == "end":
            break
    t.join(timeout=20)
    client.close()
    hello = messages[0]
    assert hello["type"] == "hello" and [b["name"] for b in hello["balls"]] == ["head", "hand"]
    assert [b["vrpn_sensor"] for b in hello["balls"]] == [0, 1]
    assert len(hello["led_position_m"]) == 3 * len(hello["led_confidence"]) == 3 * 3008
    lo, hi = hello["room"]["min_m"], hello["room"]["max_m"]
    assert lo[2] == 0.0 and hi[2] == pytest.approx(hello["room"]["ceiling_height_m"])
    poses = [m for m in messages if m["type"] == "pose"]
    for ball, name in [(0, "head"), (1, "hand")]:
        mine = [m for m in poses if m["ball"] == ball]
        # 30 Hz per ball while it is tracked (within a message; both balls are acquired from
        # nothing first), with counters of every estimate.
        span_s = mine[-1]["t_s"] - mine[0]["t_s"]
        assert span_s > 1.0 and abs(len(mine) - 1 - 30.0 * span_s) <= 3, (len(mine), span_s)
        last = mine[-1]
        assert last["name"] == name and last["locked"] and last["estimates"] > 500
        assert last["estimates"] > 10 * last["sent"]
        assert "simulation" in last["truth"]["label"] and last["truth"]["error_mm"] < 20
        assert last["flash"]["view"] < 26 and 0 <= last["flash"]["id"] < 3008
        lo_xy = [a - 0.5 for a in lo[:2]]
        hi_xy = [a + 0.5 for a in hi[:2]]
        assert all(lo_xy[k] < last["position_m"][k] < hi_xy[k] for k in range(2))
        ts = [m["t_s"] for m in mine]
        assert ts == sorted(ts)
    assert any(m["type"] == "leds" for m in messages)
    s = out["summary"]
    assert messages[-1] == {"type": "end", "steps": s["steps"], "sim_duration_s": s["sim_duration_s"], "stopped": False}
    w = web.stats()
    assert w["ws_clients_total"] == 1 and w["ws_clients_dropped"] == 0
    web.shutdown()
    server.shutdown()


def test_bad_host_and_port_are_clear_errors(capsys):
    assert cli.main(["serve", "--host", "localhost6", "--duration", "0.1", "--vrpn-port", "0"]) == 2
    assert "IPv4" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        cli.main(["serve", "--vrpn-port", "70000"])
