"""``hiball serve --foxglove-port``: a client speaking the Foxglove WebSocket protocol
(``foxglove.sdk.v1``, with the PyPI ``websockets`` client) connects, subscribes to a ball's
pose and decodes it with Foxglove's published schema (``foxglove-schemas-protobuf``)."""

from __future__ import annotations

import json
import math
import re
import struct
import subprocess
import sys
import time

import pytest

ws_client = pytest.importorskip("websockets.sync.client")
PoseInFrame = pytest.importorskip("foxglove_schemas_protobuf.PoseInFrame_pb2").PoseInFrame

# The Foxglove SDK (0.30) speaks the Foxglove WebSocket protocol as `foxglove.sdk.v1` (the
# successor of `foxglove.websocket.v1`, the same messages); the Foxglove app negotiates it.
SUBPROTOCOL = "foxglove.sdk.v1"
MESSAGE_DATA = 0x01  # server -> client binary opcode


def _foxglove_url(proc: subprocess.Popen[str], deadline: float) -> str:
    assert proc.stderr is not None
    while time.time() < deadline:
        line = proc.stderr.readline()
        if not line:
            break
        m = re.search(r"Foxglove WebSocket (ws://\S+)", line)
        if m:
            return m.group(1)
    raise AssertionError("hiball serve did not print its Foxglove address")


def test_a_foxglove_client_subscribes_and_decodes_a_pose():
    argv = [sys.executable, "-m", "hiball.cli", "serve", "--path", "walk", "--duration", "20", "--start-from-truth", "--vrpn-port", "0", "--no-viewer", "--foxglove-port", "0"]
    proc = subprocess.Popen(argv, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.time() + 30
        url = _foxglove_url(proc, deadline)
        assert url.startswith("ws://127.0.0.1:")
        with ws_client.connect(url, subprotocols=[SUBPROTOCOL], open_timeout=10) as ws:
            assert ws.subprotocol == SUBPROTOCOL
            channels: dict[str, dict] = {}
            info = None
            sub_id = 7
            subscribed = False
            pose = None
            while time.time() < deadline and pose is None:
                msg = ws.recv(timeout=5)
                if isinstance(msg, str):
                    doc = json.loads(msg)
                    if doc["op"] == "serverInfo":
                        info = doc
                    elif doc["op"] == "advertise":
                        channels.update({c["topic"]: c for c in doc["channels"]})
                    elif doc["op"] == "status" and "Unknown channel" in doc["message"] and subscribed:
                        # A subscription that raced the channel's registration: ask again.
                        time.sleep(0.2)
                        sub_id += 1
                        subscribed = False
                    if not subscribed and "/hiball/ball0/pose" in channels:
                        ws.send(json.dumps({"op": "subscribe", "subscriptions": [{"id": sub_id, "channelId": channels["/hiball/ball0/pose"]["id"]}]}))
                        subscribed = True
                    continue
                assert msg[0] == MESSAGE_DATA
                got_id, log_time_ns = struct.unpack_from("<IQ", msg, 1)
                assert got_id == sub_id and log_time_ns > 1_000_000_000 * 10**9
                pose = PoseInFrame.FromString(msg[13:])
        assert info is not None and "hiball" in info["name"]
        for topic, schema in [("/tf", "foxglove.FrameTransform"), ("/hiball/ball0/pose", "foxglove.PoseInFrame"), ("/hiball/led_scene", "foxglove.SceneUpdate"), ("/hiball/ball0/status", "hiball.BallStatus")]:
            assert channels[topic]["schemaName"] == schema and channels[topic]["encoding"] == "protobuf", channels[topic]
        assert pose is not None, "no pose message arrived"
        assert pose.frame_id == "world"
        p, q = pose.pose.position, pose.pose.orientation
        # inside the UNC lab (metres), under its ceiling, with a unit quaternion
        assert all(math.isfinite(v) for v in (p.x, p.y, p.z)) and 0.0 < p.z < 2.95
        assert abs(q.x**2 + q.y**2 + q.z**2 + q.w**2 - 1.0) < 1e-9
    finally:
        proc.terminate()
        proc.wait(timeout=20)
