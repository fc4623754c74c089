"""The pose at any time: ``Tracker.pose_at``, ``hiball simulate --predict-ms`` and the predicted
VRPN sensor of ``hiball serve --predict-ms`` (short runs)."""

from __future__ import annotations

import json
import math
import socket
import struct
import threading
import time

import numpy as np
import pytest

from hiball import cli, lab
from hiball._hiball import Tracker, VrpnServer, pose_at_limits, predicted_sensor_offset, serve_simulation


def test_pose_at_from_python():
    the_lab, _ = lab.build_lab("walk", duration_s=2.0, seed=4)
    tr = Tracker(the_lab, None, json.dumps(lab.run_options(duration_s=2.0, start_from_truth=True)))
    last = None
    for _ in range(800):
        last = tr.step(the_lab)
    assert last is not None and last["locked"]
    t = float(last["t_s"])
    now = tr.pose_at(t)
    assert now["time"] == "now" and now["locked"]
    assert np.allclose(now["position_m"], last["position_m"], atol=0, rtol=0)
    ahead = [tr.pose_at(t + ms * 1e-3) for ms in (10, 50, 100)]
    assert all(a["time"] == "predicted" for a in ahead)
    traces = [float(np.trace(np.asarray(a["covariance"])[:3, :3])) for a in [now, *ahead]]
    assert traces == sorted(traces) and traces[-1] > traces[0], traces
    past = tr.pose_at(t - 0.1)
    assert past["time"] == "past" and np.asarray(past["covariance"]).shape == (6, 6)
    max_s, history_s = pose_at_limits()
    for bad in (t + max_s + 0.01, t - history_s - 0.01, float("nan")):
        with pytest.raises(ValueError, match="t_s"):
            tr.pose_at(bad)
    with pytest.raises(ValueError, match="ball"):
        tr.pose_at(t, ball=3)


def test_pose_at_on_the_notebook_tracker():
    the_lab, _ = lab.build_lab("slow", duration_s=1.0, seed=5)
    tr = lab.Tracker(the_lab, start_from_truth=True)
    est = [tr.step() for _ in range(400)]
    t = float(est[-1]["t_s"])
    assert tr.pose_at(t)["position_m"] == list(est[-1]["position_m"])
    assert tr.pose_at(t + 0.02)["time"] == "predicted"
    assert tr.pose_at(float(est[-200]["t_s"]))["time"] == "past"
    with pytest.raises(ValueError, match="t_s"):
        tr.pose_at(t + 1.0)


def test_simulate_predict_ms_json(capsys):
    rc = cli.main(["simulate", "--path", "walk", "--duration", "2", "--seed", "3", "--start-from-truth", "--predict-ms", "20,50", "--json"])
    assert rc == 0
    s = json.loads(capsys.readouterr().out)
    pred = s["prediction"]
    assert list(pred) == ["20", "50"]
    keys = ("position_mean_mm", "position_rms_mm", "position_p99_mm", "orientation_mean_deg", "orientation_rms_deg", "orientation_p99_deg")
    for entry in pred.values():
        assert entry["samples"] > 3000
        for who in (entry, entry["baseline"], entry["hold"]):
            for k in keys:
                assert isinstance(who[k], float) and math.isfinite(who[k]) and who[k] >= 0, k
            assert who["position_p99_mm"] >= who["position_mean_mm"]
            assert who["position_rms_mm"] >= who["position_mean_mm"]
        # a walking head: any prediction beats none by far
        assert entry["position_rms_mm"] < 0.5 * entry["hold"]["position_rms_mm"]
    # errors grow with the look-ahead
    assert pred["50"]["position_rms_mm"] > pred["20"]["position_rms_mm"]
    assert pred["50"]["hold"]["orientation_rms_deg"] > pred["20"]["hold"]["orientation_rms_deg"]


@pytest.mark.parametrize("bad", ["0", "-5", "150", "nan", "20,20", "x"])
def test_simulate_predict_ms_is_checked(capsys, bad):
    with pytest.raises(SystemExit) as e:
        cli.main(["simulate", "--path", "walk", "--predict-ms", bad])
    assert e.value.code == 2
    assert "--predict-ms" in capsys.readouterr().err


def _reports(port: int, seconds: float) -> list[tuple[int, float, tuple[float, float, float]]]:
    """Every Pos_Quat report a ``tcp://`` client reads for ``seconds``: (sensor, time, position)."""
    out = []
    with socket.create_connection(("127.0.0.1", port), timeout=5) as c:
        buf = b""
        while len(buf) < 24:
            buf += c.recv(24 - len(buf))
        c.sendall(buf)
        buf = b""
        deadline = time.monotonic() + seconds
        c.settimeout(0.5)
        while time.monotonic() < deadline:
            try:
                chunk = c.recv(65536)
            except socket.timeout:
                continue
            if not chunk:
                break
            buf += chunk
            while len(buf) >= 24:
                length, sec, usec, _, msg_type, _ = struct.unpack(">IiiiiI", buf[:24])
                payload_len = length - 24
                total = 24 + payload_len + (8 - payload_len % 8) % 8
                if len(buf) < total:
                    break
                payload = buf[24 : 24 + payload_len]
                buf = buf[total:]
                if msg_type >= 0 and payload_len == 64:  # Pos_Quat: sensor, pad, pos, quat
                    out.append((struct.unpack(">i", payload[:4])[0], sec + 1e-6 * usec, struct.unpack(">3d", payload[8:32])))
    return out


def test_serve_publishes_the_predicted_sensor_and_it_leads():
    lead_s = 0.05
    the_lab, _ = lab.build_lab("walk", duration_s=1.5, seed=2)
    server = VrpnServer("127.0.0.1", 0)
    out: dict = {}

    def run():
        out["summary"] = serve_simulation(the_lab, server, None, json.dumps(lab.run_options(duration_s=1.5, start_from_truth=True)), predict_ms=lead_s * 1e3)

    t = threading.Thread(target=run)
    t.start()
    got = _reports(server.port, 1.4)
    t.join(timeout=10)
    server.shutdown()
    off = predicted_sensor_offset()
    now = [(tt, p) for s, tt, p in got if s == 0]
    ahead = [(tt, p) for s, tt, p in got if s == off]
    assert {s for s, _, _ in got} == {0, off}
    assert len(now) > 300 and len(ahead) == pytest.approx(len(now), abs=2)
    # each predicted report follows its current one, stamped the look-ahead later
    first = next(i for i, (s, _, _) in enumerate(got) if s == 0)
    pairs = list(zip(got[first::2], got[first + 1 :: 2]))
    assert all(a[0] == 0 and b[0] == off and b[1] - a[1] == pytest.approx(lead_s, abs=2e-6) for a, b in pairs[:200])
    # it leads: the pose predicted for time T is nearer the current pose reported at T than the
    # pose reported the look-ahead before T is
    times = np.array([tt for tt, _ in now])
    pos = np.array([p for _, p in now])
    pred_err, hold_err = [], []
    for tt, p in ahead:
        k = int(np.argmin(np.abs(times - tt)))
        j = int(np.argmin(np.abs(times - (tt - lead_s))))
        if abs(times[k] - tt) < 2e-3 and abs(times[j] - (tt - lead_s)) < 2e-3:
            pred_err.append(np.linalg.norm(np.asarray(p) - pos[k]))
            hold_err.append(np.linalg.norm(pos[j] - pos[k]))
    assert len(pred_err) > 100
    assert np.median(pred_err) < 0.3 * np.median(hold_err), (np.median(pred_err), np.median(hold_err))
