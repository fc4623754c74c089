"""The product loop over any device from the command line: ``hiball serve`` and ``hiball
simulate`` with ``--device tcp://HOST:PORT`` against a ``hiball cib-device`` process, and with
``--device replay:FILE.mcap``; clean stops on SIGTERM; a bad ``--device``."""

from __future__ import annotations

import json
import os
import re
import signal
import socket
import struct
import subprocess
import sys
import time

import numpy as np
import pytest

from hiball import cli

HIBALL = [sys.executable, "-m", "hiball.cli"]


def start(args: list[str]) -> subprocess.Popen[str]:
    return subprocess.Popen(HIBALL + args, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def wait_line(p: subprocess.Popen[str], pattern: str, timeout: float = 60.0) -> re.Match[str]:
    """The first stderr line of ``p`` matching ``pattern``."""
    deadline = time.monotonic() + timeout
    assert p.stderr is not None
    while time.monotonic() < deadline:
        line = p.stderr.readline()
        if not line:
            break
        m = re.search(pattern, line)
        if m:
            return m
    p.kill()
    raise AssertionError(f"no line matching {pattern!r}")


def first_pose(port: int, timeout: float = 10.0) -> tuple[float, int, tuple[float, float, float]]:
    """Connect to a VRPN server as a ``tcp://`` client and wait for the first Pos_Quat report:
    (monotonic time it arrived, sensor, position)."""
    with socket.create_connection(("127.0.0.1", port), timeout=timeout) as c:
        buf = b""
        while len(buf) < 24:
            buf += c.recv(24 - len(buf))
        assert buf.startswith(b"vrpn: ver. 07.")
        c.sendall(buf)  # our cookie, log mode 0
        buf = b""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            while len(buf) >= 24:
                length, _, _, _, msg_type, _ = struct.unpack(">IiiiiI", buf[:24])
                payload_len = length - 24
                total = 24 + payload_len + (8 - payload_len % 8) % 8
                if len(buf) < total:
                    break
                payload = buf[24 : 24 + payload_len]
                buf = buf[total:]
                if msg_type >= 0 and payload_len == 64:  # vrpn_Tracker Pos_Quat: sensor, pad, pos, quat
                    sensor = struct.unpack(">i", payload[:4])[0]
                    pos = struct.unpack(">3d", payload[8:32])
                    return time.monotonic(), sensor, pos
            chunk = c.recv(65536)
            if not chunk:
                break
            buf += chunk
    raise AssertionError("no pose report")


def test_cib_device_alone_stops_after_its_duration_of_wall_time():
    p = start(["cib-device", "--listen", "127.0.0.1:0", "--duration", "1.5"])
    wait_line(p, r"listening on 127\.0\.0\.1:(\d+)")
    t0 = time.monotonic()
    out, err = p.communicate(timeout=30)
    waited = time.monotonic() - t0
    assert p.returncode == 0, err
    assert 1.0 < waited < 3.0, waited
    assert out.startswith("served 0 connection(s)"), out


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGHUP])
def test_a_signal_stops_cib_device_with_its_summary(sig):
    p = start(["cib-device", "--listen", "127.0.0.1:0", "--duration", "60", "--json"])
    wait_line(p, r"listening on")
    time.sleep(0.3)
    p.send_signal(sig)
    out, err = p.communicate(timeout=20)
    assert p.returncode == 0, err
    assert json.loads(out)["connections"] == 0
    assert "Traceback" not in err


def test_serve_over_tcp_from_a_cold_start_publishes_within_a_second_and_stops_on_sigterm(tmp_path):
    # The host knows the unit only from its bench calibration (a quick one), never the truth.
    camera = tmp_path / "cam.json"
    assert cli.main(["calibrate", "--seed", "4", "--out", str(camera), "--repeats", "10", "--spacing-arcmin", "30", "--no-progress"]) == 0
    device = start(["cib-device", "--listen", "127.0.0.1:0", "--duration", "60", "--seed", "4"])
    try:
        port = int(wait_line(device, r"listening on 127\.0\.0\.1:(\d+)").group(1))
        record = tmp_path / "tcp.mcap"
        serve = start(["serve", "--device", f"tcp://127.0.0.1:{port}", "--camera-file", str(camera), "--duration", "10", "--vrpn-port", "0", "--no-viewer", "--record", str(record), "--json"])
        m = wait_line(serve, r"VRPN Tracker0@127\.0\.0\.1:(\d+) from tcp://")
        started = time.monotonic()
        arrived, sensor, pos = first_pose(int(m.group(1)))
        to_first_pose = arrived - started
        print(f"time to first pose over TCP from a cold start: {to_first_pose:.3f} s")
        assert to_first_pose < 1.0, to_first_pose
        assert sensor == 0 and 0.5 < pos[2] < 2.5, pos  # a head's height in the room
        time.sleep(0.5)
        serve.send_signal(signal.SIGTERM)
        out, err = serve.communicate(timeout=30)
        assert serve.returncode == 0, err
        s = json.loads(out)
        assert s["stopped"] is True and s["truth"] is False and s["balls"][0]["sensor"] == 0
        assert s["acquisitions_locked"] >= 1 and s["first_locked_s"] is not None
        assert s["published"] > 500 and s["record"]["measurements"] > s["record"]["estimates"]  # acquisition's too
        assert s["link"]["reconnects"] == 0 if "reconnects" in s["link"] else True
        # The recording, closed on SIGTERM, serves again as a device: the same estimates.
        assert cli.main(["replay", str(record), "--json"]) == 0
        assert cli.main(["simulate", "--device", f"replay:{record}", "--json"]) == 0
    finally:
        device.send_signal(signal.SIGTERM)
        device.communicate(timeout=20)
    assert device.returncode == 0


def test_simulate_on_a_replayed_recording_has_no_truth(tmp_path, capsys):
    record = tmp_path / "r.mcap"
    assert cli.main(["serve", "--path", "walk", "--duration", "0.4", "--vrpn-port", "0", "--no-viewer", "--record", str(record), "--json"]) == 0
    served = json.loads(capsys.readouterr().out)
    assert served["truth"] is True
    assert cli.main(["simulate", "--device", f"replay:{record}", "--json"]) == 0
    s = json.loads(capsys.readouterr().out)
    assert s["truth"] is False and s["exhausted"] is True
    assert s["estimates"] == served["steps"] and s["replay"]["mismatched"] == 0
    assert "rmse_mm" not in json.dumps(s)
    assert cli.main(["simulate", "--device", f"replay:{record}"]) == 0
    assert "no error, RMSE or error metric is scored" in capsys.readouterr().out


@pytest.mark.parametrize(
    "spec, says",
    [("usb:0", "is not sim, tcp://HOST:PORT or replay:FILE.mcap"), ("tcp://127.0.0.1", "write tcp://HOST:PORT"), ("tcp://h:99999", "not in 1..65535"), ("replay:/no/such.mcap", "no such recording")],
)
@pytest.mark.parametrize("command", ["serve", "simulate"])
def test_a_bad_device_is_one_line_and_exit_2(command, spec, says, capsys):
    with pytest.raises(SystemExit) as e:
        cli.main([command, "--device", spec])
    assert e.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()[-1]
    assert err.startswith(f"hiball {command}: error: argument --device: ") and says in err, err


def test_serve_names_the_vrpn_device_with_vrpn_device(capsys):
    assert cli.main(["serve", "--path", "stationary", "--duration", "0.2", "--vrpn-port", "0", "--no-viewer", "--vrpn-device", "Head0"]) == 0
    assert "VRPN Head0@127.0.0.1:" in capsys.readouterr().err


def test_serve_sim_stops_cleanly_on_sigterm(tmp_path):
    record = tmp_path / "s.mcap"
    p = start(["serve", "--path", "walk", "--duration", "30", "--vrpn-port", "0", "--no-viewer", "--record", str(record), "--json"])
    wait_line(p, r"VRPN Tracker0@")
    time.sleep(1.0)
    p.send_signal(signal.SIGTERM)
    out, err = p.communicate(timeout=30)
    assert p.returncode == 0, err
    s = json.loads(out)
    assert s["stopped"] is True and s["truth"] is True
    assert os.path.getsize(record) == s["record"]["bytes"]  # closed: summary and footer written
    assert cli.main(["replay", str(record), "--strict", "--json"]) == 0


def test_cib_run_needs_no_lab_and_matches_the_in_process_cold_start(tmp_path):
    import threading

    import numpy as np

    from hiball import ball, cib, lab

    camera = tmp_path / "cam.json"
    assert cli.main(["calibrate", "--seed", "3", "--out", str(camera), "--repeats", "10", "--spacing-arcmin", "30", "--no-progress"]) == 0
    device_lab, _ = lab.build_lab("walk", duration_s=1.0, seed=3)
    device = cib.CibDevice(device_lab, port=0)
    threading.Thread(target=device.serve, kwargs={"wall_s": 30.0}, daemon=True).start()
    got = cib.run(f"127.0.0.1:{device.port}", camera_file=camera, duration_s=0.6, seed=3)
    assert got["truth"] is False and got["balls"] == 1 and got["acquisitions_locked"] >= 1
    # In-process, the same cold start with the same camera model: the same estimates, bit for bit.
    ref_lab, _ = lab.build_lab("walk", duration_s=1.0, seed=3)
    model = ball.CameraModel.from_json(camera.read_text(), str(camera))
    ref = lab.simulate(ref_lab, camera_model=model, duration_s=0.6, seed=3)
    assert np.array_equal(got["estimates"]["position_m"], ref["position_m"])
    assert np.array_equal(got["estimates"]["locked"], ref["locked"])


def test_the_notebook_tracker_drives_a_replayed_recording(tmp_path, capsys):
    from hiball import lab

    record = tmp_path / "r.mcap"
    # Long enough for the cold start's acquisition and then 200 steps of tracking.
    assert cli.main(["serve", "--path", "walk", "--duration", "1.0", "--vrpn-port", "0", "--no-viewer", "--record", str(record), "--json"]) == 0
    capsys.readouterr()
    t = lab.Tracker(device=f"replay:{record}")
    got = [t.step() for _ in range(200)]
    assert all(np.isfinite(e["position_m"]).all() for e in got)
    assert got[-1]["t_s"] > got[0]["t_s"]
    with pytest.raises(ValueError, match="either a lab or a device"):
        lab.Tracker()


def test_a_site_served_from_a_board_over_tcp_publishes_from_a_cold_start_and_keeps_its_map(tmp_path):
    # The installation's path end to end: a site made once, the board simulating the site's lab
    # as its own process, the server tracking it over TCP with the site's calibration and
    # saving the site's LED database from balls in lock.
    site = tmp_path / "mysite"
    assert cli.main(["site", "init", str(site), "--seed", "5", "--repeats", "10"]) == 0
    toml = (site / "site.toml").read_text()
    toml = toml.replace("[server]\n", "[server]\nvrpn_port = 0\nviewer = false\n").replace("[leds]\n", "[leds]\nsave_interval_s = 1.0\n")
    (site / "site.toml").write_text(toml)
    device = start(["cib-device", "--site", str(site), "--listen", "127.0.0.1:0", "--duration", "60"])
    try:
        port = int(wait_line(device, r"listening on 127\.0\.0\.1:(\d+)").group(1))
        serve = start(["serve", "--site", str(site), "--device", f"tcp://127.0.0.1:{port}", "--duration", "4", "--json"])
        m = wait_line(serve, r"VRPN Tracker0@127\.0\.0\.1:(\d+) from tcp://")
        started = time.monotonic()
        arrived, sensor, pos = first_pose(int(m.group(1)))
        print(f"site over TCP: time to first pose from a cold start {arrived - started:.3f} s")
        assert arrived - started < 1.0
        assert sensor == 0 and 0.5 < pos[2] < 2.5, pos
        out, err = serve.communicate(timeout=60)
        assert serve.returncode == 0, err
        s = json.loads(out)
        assert s["truth"] is False and s["balls"][0]["name"] == "ball0"
        leds = s["leds"]
        assert leds["saved"] >= 2 and leds["rejected"] == 0, leds
    finally:
        device.send_signal(signal.SIGTERM)
        device.communicate(timeout=20)
    assert (site / "leds.json").exists()
    assert cli.main(["site", "show", str(site)]) == 0
