"""The CIB link (paper §4.3): a simulated CIB device (in a thread or as ``hiball cib-device`` in a
process of its own) and the host driver give the tracker the same measurements, bit for bit, as
the in-process lab."""

import json
import subprocess
import sys
import threading

import numpy as np
import pytest

from hiball import cib, cli, lab
from hiball import HiballIOError, LimitError


def _serve(device):
    out = {}
    t = threading.Thread(target=lambda: out.update(device.serve()), daemon=True)
    t.start()
    return t, out


def test_tracking_through_a_device_thread_is_bit_identical_to_simulate():
    device_lab, _ = lab.build_lab("walk", duration_s=0.6, seed=3)
    device = cib.CibDevice(device_lab, port=0, until_s=0.3)
    assert device.port > 0
    t, served = _serve(device)
    twin, _ = lab.build_lab("walk", duration_s=0.6, seed=3)
    host = cib.CibHost(f"127.0.0.1:{device.port}", twin.ceiling)
    assert host.caps["ports"] == 4 and host.caps["tethers"] == 2 and host.caps["balls"] == 1
    run = cib.track(twin, host, duration_s=0.3)
    reference_lab, _ = lab.build_lab("walk", duration_s=0.6, seed=3)
    ref = lab.simulate(reference_lab, duration_s=0.3, start_from_truth=True)  # cib.track starts from the true pose
    assert len(run["t_s"]) > 500
    assert np.array_equal(run["t_s"], ref["t_s"])
    assert np.array_equal(run["position_m"], ref["position_m"])
    assert np.array_equal(run["quat_xyzw"], ref["quat_xyzw"])
    assert np.array_equal(run["true_position_m"], ref["true_position_m"])
    link = run["link"]
    assert link["retransmits"] == 0 and link["outage_misses"] == 0 and link["measurements"] > 500
    t.join(timeout=10)
    assert not t.is_alive(), "the device stops when its clock reaches until_s"
    assert served["measurements"] == link["measurements"]


def test_host_measurements_equal_the_lab_and_refusals_raise_the_same_error():
    device_lab, _ = lab.build_lab("stationary", duration_s=1.0, seed=4)
    device = cib.CibDevice(device_lab, port=0)
    _serve(device)
    twin, _ = lab.build_lab("stationary", duration_s=1.0, seed=4)
    host = cib.CibHost(f"127.0.0.1:{device.port}", twin.ceiling, window=8)
    assert host.caps["window"] == 8
    for view, led in [(0, 1200), (3, 800), (25, 2900)]:
        assert host.measure(view, led, 1.0, 4) == twin.measure(view, led, 1.0, 4)
    # the same LED again at once breaks the 1:50 duty cycle: refused on both
    with pytest.raises(LimitError):
        twin.measure(0, 2900, 1.0, 4)
    with pytest.raises(LimitError):
        host.measure(0, 2900, 1.0, 4)
    # a batch, pipelined through the window
    n = 300
    views = np.arange(n) % 26
    leds = (np.arange(n) * 7 + 5) % len(twin.ceiling)
    cur = np.full(n, 0.8)
    integ = 1 + np.arange(n) % 8
    got = host.measure_many(views, leds, cur, integ)
    want = twin.measure_many(views, leds, cur, integ)
    for key in ("t_s", "outcome", "strength"):
        assert np.array_equal(got[key], want[key]), key
    assert np.array_equal(got["uv_m"], want["uv_m"], equal_nan=True)
    assert np.array_equal(got["var_uv_m2"], want["var_uv_m2"], equal_nan=True)
    assert got["wall_seconds"] > 0
    assert host.ping() < 1.0
    stats = host.stats()
    assert stats["max_outstanding"] == 8 and stats["device_errors"] == 1
    assert host.now_s == pytest.approx(twin.now_s, abs=0)


def test_a_faulty_link_is_detected_counted_and_recovered():
    device_lab, _ = lab.build_lab("stationary", duration_s=1.0, seed=5)
    device = cib.CibDevice(device_lab, port=0, fault_rate=0.01, fault_seed=9)
    _serve(device)
    twin, _ = lab.build_lab("stationary", duration_s=1.0, seed=5)
    host = cib.CibHost(f"127.0.0.1:{device.port}", twin.ceiling, response_timeout_s=0.01)
    n = 400
    views = np.zeros(n, dtype=np.int64)
    leds = (np.arange(n) * 11) % len(twin.ceiling)
    args = (views, leds, np.full(n, 1.0), np.full(n, 2))
    got = host.measure_many(*args)
    want = twin.measure_many(*args)
    assert np.array_equal(got["t_s"], want["t_s"]) and np.array_equal(got["strength"], want["strength"])
    s = host.stats()
    assert s["crc_errors"] + s["malformed"] > 0 and s["retransmits"] > 0 and s["duplicates"] > 0
    assert s["link_drops"] == 0


def test_an_unreachable_device_raises_an_oserror_naming_it():
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    twin, _ = lab.build_lab("stationary", duration_s=0.5, seed=1)
    with pytest.raises(HiballIOError, match=f"127.0.0.1:{port}") as e:
        cib.CibHost(f"127.0.0.1:{port}", twin.ceiling, connect_timeout_s=0.5)
    assert isinstance(e.value, OSError)


def test_cib_device_command_runs_as_its_own_process():
    proc = subprocess.Popen(
        [sys.executable, "-m", "hiball.cli", "cib-device", "--listen", "127.0.0.1:0", "--path", "walk,slow", "--duration", "0.25", "--seed", "2", "--json"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        line = proc.stderr.readline()
        assert "listening on 127.0.0.1:" in line, line
        port = int(line.split("listening on 127.0.0.1:")[1].split()[0])
        twin, _ = lab.build_lab(["walk", "slow"], duration_s=0.25, seed=2)
        host = cib.CibHost(f"127.0.0.1:{port}", twin.ceiling)
        assert host.caps["balls"] == 2
        run = cib.track(twin, host, duration_s=0.25)
        ref_lab, _ = lab.build_lab(["walk", "slow"], duration_s=0.25, seed=2)
        ref = lab.simulate(ref_lab, duration_s=0.25, start_from_truth=True)  # as cib.track does
        assert np.array_equal(run["position_m"], ref["position_m"])
        assert set(np.unique(run["ball"])) == {0, 1}
        out, err = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 0, err
    stats = json.loads(out)
    assert stats["connections"] == 1
    assert stats["measurements"] == run["link"]["measurements"]
    assert sum(stats["per_port"]) == stats["measurements"]
    assert "connected" in err and "session ended" in err


def test_cib_device_command_refuses_bad_arguments(capsys):
    with pytest.raises(SystemExit) as e:
        cli.main(["cib-device", "--listen", "nonsense"])
    assert e.value.code == 2
    assert "HOST:PORT" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        cli.main(["cib-device", "--window", "0"])
    assert "1..64" in capsys.readouterr().err
