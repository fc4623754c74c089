"""Recordings (``hiball serve --record``) and ``hiball replay``; the PyPI ``mcap`` reader checks
our MCAP files independently."""

import json

import pytest

from hiball import cli, record
from hiball._hiball import ParseError

mcap_reader = pytest.importorskip("mcap.reader")

TOPICS = {"/hiball/metadata", "/hiball/measurement", "/hiball/estimate", "/hiball/leds"}


@pytest.fixture(scope="module")
def recording(tmp_path_factory):
    path = tmp_path_factory.mktemp("rec") / "session.mcap"
    # From nothing: acquisition first (≈ 0.3 s), then tracking.
    argv = ["serve", "--path", "walk", "--duration", "1.5", "--vrpn-port", "0", "--record", str(path), "--json"]
    assert cli.main(argv) == 0
    return path


def test_the_pypi_mcap_reader_reads_our_file(recording, capsys):
    with open(recording, "rb") as f:
        reader = mcap_reader.make_reader(f)
        summary = reader.get_summary()
        assert summary is not None and summary.statistics is not None
        topics = {c.topic: c for c in summary.channels.values()}
        assert set(topics) == TOPICS
        for c in topics.values():
            assert c.message_encoding == "json"
            schema = summary.schemas[c.schema_id]
            assert schema.encoding == "jsonschema" and schema.name.startswith("hiball.")
            json.loads(schema.data)
        counts: dict[str, int] = {}
        estimates = []
        for schema, channel, message in reader.iter_messages():
            counts[channel.topic] = counts.get(channel.topic, 0) + 1
            doc = json.loads(message.data)
            assert message.log_time == message.publish_time
            if channel.topic == "/hiball/estimate":
                estimates.append(doc)
    stats = summary.statistics
    assert stats.message_count == sum(counts.values())
    assert {summary.channels[k].topic: v for k, v in stats.channel_message_counts.items()} == counts
    assert counts["/hiball/metadata"] == 1
    ours = record.read(recording)
    assert len(ours["t_s"]) == len(estimates) == counts["/hiball/estimate"]
    assert ours["measurements"] == counts["/hiball/measurement"]
    assert [e["t_s"] for e in estimates] == list(ours["t_s"])
    assert ours["metadata"]["ceiling"]["leds"] == 3008
    assert len(ours["metadata"]["balls"]) == 1
    assert stats.message_start_time <= stats.message_end_time


def test_a_recording_knows_the_ceiling_seed_and_unit_it_belongs_to(recording):
    from hiball import _hiball
    from hiball.ceiling import Ceiling

    meta = record.read(recording)["metadata"]
    ident = meta["identity"]
    assert ident["layout_digest"] == json.loads(_hiball.identity_for_ceiling(Ceiling.unc_default(), 1))["layout_digest"]
    assert ident["sim_seed"] == 1 and ident["software"].startswith("hiball ") and "metres" in ident["units"]
    assert [b["unit"] for b in meta["balls"]] == [_hiball.simulated_unit(1, 0)]


def test_replay_with_the_recorded_tuning_is_bit_for_bit(recording, capsys):
    assert cli.main(["replay", str(recording), "--json"]) == 0
    r = json.loads(capsys.readouterr().out)
    assert r["estimates"] > 500 and r["identical"] == r["estimates"], r
    assert r["position_rms_m"] == 0.0 and not r["config_changed"]


@pytest.fixture(scope="module")
def privileged_recording(tmp_path_factory):
    path = tmp_path_factory.mktemp("rec") / "privileged.mcap"
    argv = ["serve", "--path", "walk", "--duration", "0.5", "--start-from-truth", "--vrpn-port", "0", "--record", str(path), "--json"]
    assert cli.main(argv) == 0
    return path


def test_another_tuning_is_refused_on_a_session_acquired_from_nothing(recording, tmp_path, capsys):
    tuning = tmp_path / "tuning.json"
    tuning.write_text(json.dumps({"format": "hiball-tuning", "version": 1, "tracker": {"filter": {"gate_chi2": 4.0}}}))
    assert cli.main(["replay", str(recording), "--tuning", str(tuning)]) == 2
    err = capsys.readouterr().err
    assert "acquired from nothing" in err and "--start-from-truth" in err and str(recording) in err


def test_replay_with_another_tuning_reports_the_difference(privileged_recording, tmp_path, capsys):
    recording = privileged_recording
    tuning = tmp_path / "tuning.json"
    tuning.write_text(json.dumps({"format": "hiball-tuning", "version": 1, "tracker": {"filter": {"gate_chi2": 4.0, "position_noise_m2_per_s3": [40.0, 40.0, 40.0]}}}))
    assert cli.main(["replay", str(recording), "--tuning", str(tuning)]) == 0
    out = capsys.readouterr().out
    assert "estimates differ" in out and "position    RMS" in out
    r = record.replay(recording, tuning=str(tuning))
    assert r["config_changed"] and r["identical"] < r["estimates"]
    assert 0.0 < r["position_rms_m"] < 0.05
    assert r["replayed_position_m"].shape == (r["estimates"], 3)


def test_truncated_and_corrupt_files(recording, tmp_path, capsys):
    data = recording.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: len(data) // 2])
    with pytest.raises(ParseError, match=r"cut\.mcap.*truncated.*not closed"):
        record.read(cut)
    # replay takes what a cut file holds, and says so
    assert cli.main(["replay", str(cut)]) == 0
    out = capsys.readouterr().out
    assert "warning: truncated" in out and "identical, bit for bit" in out
    assert cli.main(["replay", str(cut), "--strict"]) == 2
    assert "truncated" in capsys.readouterr().err
    bad = tmp_path / "bad.mcap"
    flipped = bytearray(data)
    flipped[len(data) // 3] ^= 0x04
    bad.write_bytes(bytes(flipped))
    assert cli.main(["replay", str(bad)]) == 2
    err = capsys.readouterr().err
    assert "bad.mcap" in err and ("CRC mismatch" in err or "byte" in err), err
    assert cli.main(["replay", str(tmp_path / "missing.mcap")]) == 2
    assert "missing.mcap" in capsys.readouterr().err


def test_a_killed_server_leaves_a_recording_that_replays(tmp_path):
    import os
    import signal
    import subprocess
    import sys
    import time

    path = tmp_path / "killed.mcap"
    argv = [sys.executable, "-m", "hiball.cli", "serve", "--duration", "30", "--vrpn-port", "0", "--record", str(path)]
    proc = subprocess.Popen(argv, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline = time.time() + 60
        # wait until well past the metadata, the first LED snapshot (~0.7 MB) and acquisition's
        # measurements (the run starts from nothing)
        while time.time() < deadline and (not path.exists() or path.stat().st_size < 3_000_000):
            time.sleep(0.05)
        assert path.exists() and path.stat().st_size >= 3_000_000, "the recording did not grow"
    finally:
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(timeout=10)
    with pytest.raises(ParseError, match=r"killed\.mcap.*truncated.*not closed"):
        record.read(path)
    r = record.replay(path)
    assert r["truncated"] and r["estimates"] > 500
    assert r["identical"] == r["estimates"], r
