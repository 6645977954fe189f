"""The live monitor on an LCM status stream (issue 19): memq:// in one process, LCM log
files across processes; the stream as it comes; the record; the real Panda run."""

import json
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from drake import lcmt_drake_signal, lcmt_iiwa_status, lcmt_panda_status
from pydrake.lcm import DrakeLcm
from synthetic_logs import arm_log, arm_plant_from_urdf

from drake_fdi import analyze_log
from drake_fdi.arm import PAPER_FRICTION
from drake_fdi.diagnosis import Diagnosis, Status
from drake_fdi.lcm_messages import (
    JointMap,
    StatusCodec,
    check_lcm_url,
    verdict_coordinates,
)
from drake_fdi.live import LiveMonitor, StreamConfig
from drake_fdi.logs import load_log
from drake_fdi.player import InjectedFault, Recording, play

ROOT = Path(__file__).resolve().parent.parent
DATA = Path(
    os.environ.get("DRAKE_FDI_PANDA_DATA", ROOT.parent / "shared" / "data" / "franka_panda_gaz2019")
)
ONSET = 3.0


@pytest.fixture(scope="module")
def plant():
    return arm_plant_from_urdf()


@pytest.fixture(scope="module")
def faulty(plant):
    """The arm's log (6 s at 1 kHz) with a loss of efficiency K = 0.2 on J2 from 3 s,
    as the commanded torque the faulty actuator needed."""
    t, x, u = arm_log(plant, duration=6.0)
    recording = recording_of(t, x, u)
    return InjectedFault("efficiency", 1, 0.2, start=ONSET).apply(recording)


def recording_of(t, x, u):
    return Recording(t, x[:, :2], x[:, 2:], u, u.copy(), ("J1", "J2"), "the arm")


def messages(recording, *, utime_start=0, message="panda"):
    from drake_fdi.player import utimes

    codec = StatusCodec(message, recording.num_joints)
    stamps = utimes(recording, utime_start)
    return stamps, codec.encode(
        stamps, recording.position, recording.velocity, recording.commanded, recording.measured
    )


def monitor_of(plant, **kwargs):
    kwargs.setdefault("threshold", 0.05)
    return LiveMonitor(plant, PAPER_FRICTION, message="panda", **kwargs)


def feed(monitor, data, *, chunks=(1, 7, 64, 3)):
    """Handles the messages in batches of varied sizes."""
    k, i = 0, 0
    while k < len(data):
        n = chunks[i % len(chunks)]
        for item in data[k : k + n]:
            monitor.handle(item)
        monitor.process()
        k, i = k + n, i + 1


def same_verdict(a: Diagnosis, b: Diagnosis, tol=1e-9):
    assert a.status == b.status and a.isolated == b.isolated and a.partial == b.partial
    assert (a.detection_time is None) == (b.detection_time is None)
    if a.detection_time is not None:
        assert abs(a.detection_time - b.detection_time) < tol
    np.testing.assert_allclose(a.magnitude, b.magnitude, atol=tol)
    np.testing.assert_allclose(a.correlation, b.correlation, atol=tol)
    np.testing.assert_allclose(a.best_fit, b.best_fit, atol=tol)
    assert a.interruptions == b.interruptions
    assert abs(a.invalid_time - b.invalid_time) < tol


def analysis_of_record(plant, folder, name="log.csv", **kwargs):
    kwargs.setdefault("threshold", 0.05)
    t, x, u, _ = load_log(folder / name, plant)
    return analyze_log(plant, t, x, u, model=PAPER_FRICTION, invalid="skip", **kwargs).diagnosis


# -- one process, memq:// -------------------------------------------------------------
def test_memq_stream_verdict_equals_analyze_log_on_the_received_samples(plant, faulty, tmp_path):
    lcm = DrakeLcm("memq://")
    printed = []
    monitor = monitor_of(
        plant, publish="FDI_STATUS", record=tmp_path / "rec", report=printed.append
    )
    verdicts = []
    lcm.Subscribe("FDI_STATUS", lambda b: verdicts.append(lcmt_drake_signal.decode(b)))
    stamps, data = messages(faulty)
    monitor.subscribe(lcm)  # memq:// delivers to the subscribers of the moment
    for k in range(0, len(data), 50):  # the robot publishes; the monitor polls
        for item in data[k : k + 50]:
            lcm.Publish("PANDA_STATUS", item)
        monitor.poll(lcm, 0.0)
    live = monitor.close()  # publishes the final verdict
    lcm.HandleSubscriptions(0)
    assert live.status == Status.ISOLATED and live.isolated_faults.keys() == {"J2-f2"}
    assert ONSET < live.detection_time < ONSET + 0.5
    assert live.isolated_faults["J2-f2"] == pytest.approx(0.2, rel=0.02)
    same_verdict(live, analysis_of_record(plant, tmp_path / "rec"))
    # what it printed: the start, the detection, the isolation, the stop
    assert printed[0].startswith(
        "monitoring PANDA_STATUS: panda message joints 1..2 -> J1, J2 (in the plant's "
        "actuator order); u = the commanded torque (joint_torque_desired); t = 0 s at utime 0"
    )
    lines = [p for p in printed if "fault detected" in p]
    assert lines[0].endswith("isolating (the verdict comes 2 s after the detection)")
    assert (
        lines[1].startswith(f"t = {live.detection_time + 2.0:.1f}") or "isolated: J2-f2" in lines[1]
    )
    assert "isolated: J2-f2 (J2: loss of efficiency, K = 0.2" in lines[1]
    # the verdict message: the layout, and its values after the isolation
    last = verdicts[-1]
    assert list(last.coord) == verdict_coordinates(monitor.labels)
    values = dict(zip(last.coord, last.val, strict=True))
    assert values["detected"] == 1.0 and values["status"] == float(Status.ISOLATED)
    assert values["detection_time"] == pytest.approx(live.detection_time)
    assert values["isolated:J2-f2"] == 1.0 and values["isolated:J1-f1"] == 0.0
    assert values["magnitude:J2-f2"] == pytest.approx(0.2, rel=0.02)
    assert values["samples"] == len(data) and values["dropped"] == 0 and values["run"] == 1
    assert last.timestamp == stamps[-1] // 1000
    before = [v for v in verdicts if dict(zip(v.coord, v.val, strict=True))["time"] < ONSET]
    assert before and all(dict(zip(v.coord, v.val, strict=True))["detected"] == 0 for v in before)


def test_the_verdict_does_not_depend_on_how_messages_are_batched(plant, faulty):
    _, data = messages(faulty)
    verdicts = []
    for chunks in ((1,), (512,), (3, 100, 1, 17)):
        monitor = monitor_of(plant)
        feed(monitor, data, chunks=chunks)
        verdicts.append(monitor.close())
    for other in verdicts[1:]:
        same_verdict(verdicts[0], other, tol=1e-9)


def test_decoded_message_objects_are_taken_as_bytes_are(plant, faulty):
    stamps, data = messages(faulty)
    monitor = monitor_of(plant)
    for item in data[:3000]:
        monitor.handle(lcmt_panda_status.decode(item))
    monitor.process()
    as_bytes = monitor_of(plant)
    feed(as_bytes, data[:3000])
    np.testing.assert_allclose(monitor.state, as_bytes.state, rtol=1e-12, atol=1e-12)


def test_a_command_without_gravity_gets_the_models_gravity_added(plant, faulty, tmp_path):
    """A driver that compensates gravity itself (libfranka's tau_J_d) publishes u − G(q):
    with torque="commanded+gravity" the monitor sees u again, to the end of the stream
    and into its record (issue 30: it crashed at the first message with a record)."""
    from dataclasses import replace

    context = plant.CreateDefaultContext()
    gravity = np.empty_like(faulty.commanded)
    for k, q in enumerate(faulty.position):
        plant.SetPositions(context, q)
        gravity[k] = -plant.CalcGravityGeneralizedForces(context)  # G(q), the paper's
    without = replace(faulty, commanded=faulty.commanded - gravity)
    _, data = messages(without)
    monitor = monitor_of(plant, torque="commanded+gravity", record=tmp_path / "rec")
    feed(monitor, data)
    _, reference = messages(faulty)
    as_commanded = monitor_of(plant)
    feed(as_commanded, reference)
    same_verdict(monitor.close(), as_commanded.close(), tol=1e-9)
    assert monitor.events[0].text.endswith(
        "u = the commanded+gravity torque (joint_torque_desired + the model's G(q)); t = 0 s "
        "at utime 0"
    )
    assert monitor.stats.samples == len(data)
    session = json.loads((tmp_path / "rec" / "session.json").read_text())
    assert (session["torque"], session["torque_field"]) == (
        "commanded+gravity",
        "joint_torque_desired + G(q)",
    )
    saved = json.loads((tmp_path / "rec" / "diagnosis.json").read_text())
    assert Diagnosis.from_dict(saved["diagnosis"]).isolated_faults.keys() == {"J2-f2"}


# -- the stream as it comes -----------------------------------------------------------
def test_duplicates_and_out_of_order_messages_are_discarded_and_counted(plant, faulty, tmp_path):
    _, data = messages(faulty)
    stream = list(data)
    stream.insert(1001, data[1000])  # a duplicate
    stream.insert(2001, data[1995])  # 6 ms late
    stream[2500], stream[2501] = stream[2501], stream[2500]  # swapped: the later one is lost
    printed = []
    monitor = monitor_of(plant, record=tmp_path / "rec", report=printed.append)
    feed(monitor, stream)
    live = monitor.close()
    assert (monitor.stats.duplicates, monitor.stats.out_of_order) == (1, 2)
    assert monitor.stats.messages == len(data) + 2
    assert any(
        "discarded 1 duplicate and 0 out-of-order message(s) (so far 1 and 0)" in p for p in printed
    )
    assert monitor.stats.gaps == 0  # the swapped one left a 2 ms step: one period lost
    same_verdict(live, analysis_of_record(plant, tmp_path / "rec"))


def test_dropped_messages_feed_an_invalid_sample_and_are_reported(plant, faulty, tmp_path):
    _, data = messages(faulty)
    stream = data[:1500] + data[1520:2600] + data[4000:]  # 20 ms and 1.4 s lost
    printed = []
    monitor = monitor_of(plant, record=tmp_path / "rec", report=printed.append)
    feed(monitor, stream)
    live = monitor.close()
    stats = monitor.stats
    assert (stats.gaps, stats.lost) == (2, 20 + 1400)
    assert stats.lost_time == pytest.approx(0.021 + 1.401)
    assert printed[2] == (
        "t = 1.4990 s: stream: 20 message(s) lost (21 ms without data; 1 gap(s), 20 lost so "
        "far): no energy counted across it, monitoring resumes at the next message"
    )
    assert live.interruptions == 2 and live.invalid_time == pytest.approx(0.021 + 1.401)
    t, x, _, _ = load_log(tmp_path / "rec" / "log.csv", plant)
    bad = np.flatnonzero(np.isnan(x).any(axis=1))
    # one invalid row 1 ms into each gap, and every 0.5 s across the long one
    np.testing.assert_allclose(t[bad], [1.5, 2.6, 3.1, 3.6], atol=1e-12)
    assert np.diff(t).max() <= 0.5 + 1e-9
    same_verdict(live, analysis_of_record(plant, tmp_path / "rec"))


def test_single_lost_messages_are_counted(plant, faulty):
    """Every 10th message lost, one at a time (steps of exactly 2 periods): 410 of 4097
    lost, counted (they were not: a step of 2 periods was no gap), integrated across."""
    _, data = messages(faulty)
    kept = [m for k, m in enumerate(data[:4097]) if k % 10 != 5]
    printed = []
    monitor = monitor_of(plant, stream=StreamConfig(sample_period=1e-3), report=printed.append)
    feed(monitor, kept)
    live = monitor.close()
    stats = monitor.stats
    assert (stats.lost, stats.lost_short, stats.gaps) == (410, 410, 0)
    assert stats.samples == 4097 - 410 and live.interruptions == 0
    lost = [p for p in printed if "lost one at a time" in p]
    assert lost[0] == (
        "t = 0.0040 s: stream: 8 message(s) lost one at a time (steps of 2 periods or less; "
        "8 lost so far): integrated across them, monitoring goes on"
    )
    assert len(lost) == 1  # rate-limited (the first batch: 8), all counted


def test_a_sample_period_far_from_the_streams_or_a_utime_in_ms_is_refused(plant, faulty):
    """--period 1e-9, 1e-4 or 10 on a 1 kHz stream made every message a gap (3 995 904
    "lost") and a faulty stream end "no fault detected"; a utime in ms (steps of 1) was
    monitored as 4 ms of motion."""
    _, data = messages(faulty)
    for period in (1e-9, 1e-4, 5e-4, 10.0):  # 5e-4: every 1 ms step would be 1 lost
        monitor = monitor_of(plant, stream=StreamConfig(sample_period=period))
        with pytest.raises(ValueError) as e:
            feed(monitor, data[:200])
        assert str(e.value) == (
            f"sample_period {period:g} s does not fit the stream on PANDA_STATUS (its median "
            "step over the first 10 messages: 1 ms): it must be in (0.6667 ms, 10 ms] (below, "
            "every step would count as lost messages; above, it is more than 10 x off); give "
            "the robot's sample period, or none to measure it"
        )
        assert monitor.stats.samples == 0  # nothing monitored
    in_ms = messages_with_utimes(faulty, np.arange(len(faulty.time)))
    for stream in (StreamConfig(), StreamConfig(sample_period=1e-3)):
        monitor = monitor_of(plant, stream=stream)
        with pytest.raises(ValueError) as e:
            feed(monitor, in_ms[:200])
        n = 100 if stream.sample_period is None else 10
        assert str(e.value) == (
            "the stream on PANDA_STATUS: utime must be microseconds (a sample every 10 to "
            f"1e+06 µs); the median step of the first {n} messages is 1 utime unit(s) (is it "
            "in milliseconds?)"
        )
        assert monitor.stats.samples == 0
    monitor = monitor_of(plant, stream=StreamConfig(sample_period=2e-3))  # 2 x: accepted
    feed(monitor, data[:200])
    assert monitor.stats.samples == 200 and monitor.measured_period == 1e-3


def test_monitor_period_is_checked_against_the_stream(faulty, tmp_path, capsys):
    from drake_fdi.cli import main

    log = tmp_path / "arm.lcmlog"
    lcm = DrakeLcm(f"file://{log}?mode=w")
    for item in messages(faulty)[1][:200]:
        lcm.Publish("PANDA_STATUS", item)
    del lcm
    argv = ["monitor", "--lcm-url", f"file://{log}", "--out", str(tmp_path / "rec")]
    assert main([*argv, "--period", "10", "--exit-when-silent", "2"]) == 2
    err = capsys.readouterr().err
    assert err == (
        "drake-fdi: error: --period 10 s does not fit the stream on PANDA_STATUS (its median "
        "step over the first 10 messages: 1 ms): it must be in (0.6667 ms, 10 ms] (below, "
        "every step would count as lost messages; above, it is more than 10 x off); give the "
        "robot's sample period, or none to measure it\n"
    )


def messages_with_utimes(recording, stamps):
    codec = StatusCodec("panda", recording.num_joints)
    return codec.encode(
        stamps, recording.position, recording.velocity, recording.commanded, recording.measured
    )


def test_nan_and_inf_values_follow_the_invalid_data_rule(plant, faulty, tmp_path):
    recording = faulty
    velocity = recording.velocity.copy()
    velocity[1200:1210, 0] = np.nan
    velocity[1700, 1] = np.inf
    from dataclasses import replace

    _, data = messages(replace(recording, velocity=velocity))
    printed = []
    monitor = monitor_of(plant, record=tmp_path / "rec", report=printed.append)
    feed(monitor, data)
    live = monitor.close()
    assert monitor.stats.invalid == 11
    noted = [p for p in printed if "sample(s) with NaN, inf or absurd values" in p]
    assert len(noted) == 1 and noted[0].startswith("t = 1.2000 s: stream: ")  # rate-limited
    assert live.interruptions == 2 and live.status == Status.ISOLATED
    same_verdict(live, analysis_of_record(plant, tmp_path / "rec"))


def test_a_robot_restart_starts_a_fresh_run_and_log(plant, faulty, tmp_path):
    _, first = messages(faulty)
    nominal = recording_of(*arm_log(plant, duration=2.5))
    _, second = messages(nominal, utime_start=100)  # utime back to ~0: a restart
    printed = []
    monitor = monitor_of(plant, record=tmp_path / "rec", report=printed.append)
    feed(monitor, first + second)
    live = monitor.close()
    assert monitor.stats.restarts == 1
    assert any(
        "the robot restarted (utime went back by 5.9989 s): a new run, a fresh monitor" in p
        for p in printed
    )
    runs = monitor.runs
    assert [r["log"] for r in runs] == ["log.csv", "log-2.csv"]
    assert runs[1]["utime_origin"] == 100
    assert Diagnosis.from_dict(runs[0]["diagnosis"]).isolated_faults.keys() == {"J2-f2"}
    assert not live.detected  # the new run: nominal
    same_verdict(
        Diagnosis.from_dict(runs[0]["diagnosis"]), analysis_of_record(plant, tmp_path / "rec")
    )
    same_verdict(live, analysis_of_record(plant, tmp_path / "rec", "log-2.csv"))
    saved = json.loads((tmp_path / "rec" / "diagnosis.json").read_text())
    assert [r["log"] for r in saved["runs"]] == ["log.csv", "log-2.csv"]
    assert saved["stream"]["restarts"] == 1 and Diagnosis.from_dict(saved["diagnosis"]) == live


def test_a_wrong_joint_count_is_an_error_before_monitoring_starts(plant, tmp_path):
    codec = StatusCodec("panda", 7)
    data = codec.encode([0, 1000], np.zeros((2, 7)), np.zeros((2, 7)), np.zeros((2, 7)))
    monitor = monitor_of(plant, record=tmp_path / "rec")
    monitor.handle(data[0])
    with pytest.raises(ValueError) as e:
        monitor.process()
    assert str(e.value) == (
        "the first message on PANDA_STATUS has num_joints = 7; the monitor maps 2 joints in "
        "the plant's actuator order: J1, J2 (is the plant the robot that publishes, and the "
        "message type its driver's? give joint_map, or --joints, to map the message's joints)"
    )
    assert monitor.state is None and list((tmp_path / "rec").iterdir()) == []
    iiwa = StatusCodec("iiwa", 2).encode([0], np.zeros((1, 2)), np.zeros((1, 2)), np.zeros((1, 2)))
    other = monitor_of(plant)
    other.handle(iiwa[0])
    with pytest.raises(ValueError, match=r"^the first message on PANDA_STATUS is not an encoded "):
        other.process()


def test_later_malformed_messages_are_dropped_and_counted(plant, faulty):
    _, data = messages(faulty)
    wrong = StatusCodec("panda", 7).encode(
        [5], np.zeros((1, 7)), np.zeros((1, 7)), np.zeros((1, 7))
    )
    monitor = monitor_of(plant)
    feed(monitor, data[:100] + wrong + [b"garbage"] + data[100:200])
    monitor.close()
    assert monitor.stats.malformed == 2 and monitor.stats.samples == 200


def test_silence_makes_the_verdict_stale_and_the_monitor_keeps_listening(plant, faulty):
    lcm = DrakeLcm("memq://")
    published = []
    lcm.Subscribe("FDI", lambda b: published.append(lcmt_drake_signal.decode(b)))
    printed = []
    # stale after 0.3 s: far above what 500 messages take on a loaded machine
    stream = StreamConfig(stale_after=0.3, publish_period=0.01)
    monitor = monitor_of(plant, publish="FDI", stream=stream, report=printed.append)
    _, data = messages(faulty)
    monitor.subscribe(lcm)

    def stale():
        values = dict(zip(published[-1].coord, published[-1].val, strict=True))
        return values["stale"]

    monitor.poll(lcm, 0.03)
    assert stale() == 1.0  # nothing heard yet
    for item in data[:500]:
        lcm.Publish("PANDA_STATUS", item)
    monitor.poll(lcm, 0.02)
    assert stale() == 0.0
    started = time.monotonic()
    monitor.poll(lcm, 0.6)
    assert time.monotonic() - started < 1.2  # a bounded wait
    assert stale() == 1.0 and monitor.stats.stale == 1
    assert printed[-1] == (
        "stream: no message on PANDA_STATUS for 0.3 s: the verdict is stale (still listening)"
    )
    for item in data[500:600]:
        lcm.Publish("PANDA_STATUS", item)
    monitor.poll(lcm, 0.02)
    assert stale() == 0.0 and printed[-1] == "stream: messages on PANDA_STATUS again"
    assert monitor.stats.samples == 600
    monitor.close()


def test_a_consumer_that_falls_behind_says_so(plant, faulty):
    _, data = messages(faulty)
    printed = []
    monitor = monitor_of(plant, stream=StreamConfig(backlog_warning=300), report=printed.append)
    for item in data[:1000]:
        monitor.handle(item)
    assert monitor.backlog == 1000
    monitor.process()
    assert printed[0] == "stream: falling behind: 1000 samples queued (more than 300)"
    monitor.handle(data[1000])
    monitor.process()
    assert printed[-1] == "stream: caught up (1 samples queued)"
    assert monitor.stats.max_backlog == 1000
    monitor.close()


def test_a_long_pause_starts_a_new_run(plant, faulty):
    _, data = messages(faulty)
    _, later = messages(recording_of(*arm_log(plant, duration=0.5)), utime_start=100_000_000)
    monitor = monitor_of(plant, stream=StreamConfig(new_run_after=30.0))
    feed(monitor, data[:2000] + later)
    monitor.close()
    assert monitor.stats.new_runs == 1 and len(monitor.runs) == 2


# -- the record -----------------------------------------------------------------------
def test_the_record_is_a_log_a_journal_and_a_diagnosis(plant, faulty, tmp_path):
    _, data = messages(faulty)
    monitor = monitor_of(plant, record=tmp_path / "rec")
    feed(monitor, data)
    live = monitor.close()
    folder = tmp_path / "rec"
    assert sorted(p.name for p in folder.iterdir()) == [
        "diagnosis.json",
        "log.csv",
        "session.json",
        "verdicts.jsonl",
    ]
    events = [json.loads(line) for line in (folder / "verdicts.jsonl").read_text().splitlines()]
    assert [e["event"] for e in events] == ["start", "period", "verdict", "verdict", "stop"]
    assert Diagnosis.from_dict(events[3]["diagnosis"]) == live
    session = json.loads((folder / "session.json").read_text())
    assert session["torque_field"] == "joint_torque_desired" and session["joints"] == ["J1", "J2"]
    assert session["sample_period"] == pytest.approx(1e-3)
    t, x, u, info = load_log(folder / "log.csv", plant)
    assert len(t) == len(data) and info["signals"] == "recorded"
    np.testing.assert_array_equal(x[:, 2:], faulty.velocity)  # exact: shortest round-trip
    np.testing.assert_array_equal(u, faulty.commanded)
    with pytest.raises(ValueError) as e:
        monitor_of(plant, record=folder)
    assert str(e.value) == (
        f"record {str(folder)!r} already holds a monitor record (diagnosis.json); choose "
        "another folder or remove it"
    )


def disk_full_after(monkeypatch, folder, budget):
    """os.write into ``folder`` takes ``budget`` bytes in all, as a full disk does: the
    write that crosses it is partial, the next raises ENOSPC."""
    import errno

    real, left = os.write, [budget]

    def write(fd, data):
        try:
            path = os.readlink(f"/proc/self/fd/{fd}")
        except OSError:
            path = ""
        if not path.startswith(str(folder)):
            return real(fd, data)
        if left[0] <= 0:
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        n = min(len(data), left[0])
        left[0] -= n
        return real(fd, bytes(data[:n]))

    monkeypatch.setattr(os, "write", write)


def test_on_a_full_disk_the_monitor_goes_on_and_its_log_ends_with_a_whole_line(
    plant, faulty, tmp_path, monkeypatch, capsys
):
    """Issue 30: the log ended in a torn line (analyze refused the whole record) and the
    monitor died with a raw OSError: no more monitoring, publishing, diagnosis.json."""
    folder = tmp_path / "rec"
    disk_full_after(monkeypatch, folder, 100_000)
    lcm = DrakeLcm("memq://")
    verdicts = []
    lcm.Subscribe("FDI", lambda b: verdicts.append(lcmt_drake_signal.decode(b)))
    monitor = monitor_of(plant, publish="FDI", record=folder)
    _, data = messages(faulty)
    monitor.subscribe(lcm)
    for k in range(0, len(data), 50):
        for item in data[k : k + 50]:
            lcm.Publish("PANDA_STATUS", item)
        monitor.poll(lcm, 0.0)
    live = monitor.close()
    lcm.HandleSubscriptions(0)
    assert live.isolated_faults.keys() == {"J2-f2"} and monitor.stats.samples == len(data)
    values = dict(zip(verdicts[-1].coord, verdicts[-1].val, strict=True))
    assert values["status"] == float(Status.ISOLATED) and values["samples"] == len(data)
    assert capsys.readouterr().err == (
        f"record {str(folder)!r}: cannot write log.csv (No space left on device): the record "
        "stops here (every line in it whole); monitoring and publishing go on\n"
    )
    text = (folder / "log.csv").read_text()
    assert text.endswith("\n") and len({line.count(",") for line in text.splitlines()}) == 1
    t, _, _, _ = load_log(folder / "log.csv", plant)  # what analyze reads: every whole row
    assert 100 < len(t) < len(data)
    saved = json.loads((folder / "diagnosis.json").read_text())  # it had room
    assert Diagnosis.from_dict(saved["diagnosis"]) == live
    assert saved["record_failure"].startswith(f"record {str(folder)!r}: cannot write log.csv")
    for line in (folder / "verdicts.jsonl").read_text().splitlines():
        json.loads(line)


def test_on_a_disk_full_at_start_the_monitor_monitors_without_a_record(
    plant, faulty, tmp_path, monkeypatch, capsys
):
    import errno

    import drake_fdi._journal

    def no_room(path, text):
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    folder = tmp_path / "rec"
    disk_full_after(monkeypatch, folder, 0)
    monkeypatch.setattr(drake_fdi._journal, "write_atomic", no_room)
    monitor = monitor_of(plant, record=folder)
    _, data = messages(faulty)
    feed(monitor, data)
    live = monitor.close()
    assert live.isolated_faults.keys() == {"J2-f2"} and monitor.stats.samples == len(data)
    assert capsys.readouterr().err == (
        f"record {str(folder)!r}: cannot write log.csv (No space left on device): the record "
        "stops here (every line in it whole); monitoring and publishing go on\n"
    )
    assert list(folder.iterdir()) == []  # no empty or torn file
    assert monitor.runs[0]["log"] is None


@pytest.mark.sim
def test_monitor_under_a_file_size_limit_keeps_whole_lines_and_says_so_once(
    plant, faulty, tmp_path
):
    """A real limit (RLIMIT_FSIZE: writes past it fail with EFBIG, the one that crosses
    it is partial), through the command line: one line on stderr, no traceback, the
    verdict, a log analyze reads."""
    lcmlog = tmp_path / "arm.lcmlog"
    lcm = DrakeLcm(f"file://{lcmlog}?mode=w")
    for item in messages(faulty)[1]:
        lcm.Publish("PANDA_STATUS", item)
    del lcm
    limit = 64 * 1024
    script = (
        "import resource, signal, sys\n"
        "signal.signal(signal.SIGXFSZ, signal.SIG_IGN)\n"
        f"resource.setrlimit(resource.RLIMIT_FSIZE, ({limit}, {limit}))\n"
        "from drake_fdi.cli import main\n"
        "sys.exit(main(sys.argv[1:]))\n"
    )
    out = tmp_path / "rec"
    watched = subprocess.run(
        [sys.executable, "-c", script, "monitor", "--lcm-url", f"file://{lcmlog}",
         "--threshold", "0.05", "--out", str(out), "--exit-when-silent", "1"],
        capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert watched.returncode == 0, watched.stderr
    assert watched.stderr == (
        f"record {str(out)!r}: cannot write log.csv (File too large): the record stops here "
        "(every line in it whole); monitoring and publishing go on\n"
    )
    assert "isolated: J2-f2" in watched.stdout
    text = (out / "log.csv").read_text()
    assert len(text) <= limit and text.endswith("\n")
    t, _, _, _ = load_log(out / "log.csv", plant)
    assert len(t) > 100
    saved = json.loads((out / "diagnosis.json").read_text())
    assert Diagnosis.from_dict(saved["diagnosis"]).isolated_faults.keys() == {"J2-f2"}


def test_the_csv_journal_writes_whole_lines_within_its_write_period(tmp_path):
    from drake_fdi._journal import CsvJournal, Syncer

    syncer = Syncer(period=0.05)
    log = CsvJournal(tmp_path / "a.csv", ["time", "x"], syncer=syncer, write_period=0.05)
    log.append(np.array([[0.0, 1.0]]))
    assert (tmp_path / "a.csv").read_text() == "time,x\n"  # within the write period
    time.sleep(0.06)
    log.append(np.array([[0.001, np.nan], [0.002, 1 / 3]]))
    assert (
        tmp_path / "a.csv"
    ).read_text() == "time,x\n0.0,1.0\n0.001,nan\n0.002,0.3333333333333333\n"
    log.close()
    syncer.stop()


# -- messages -------------------------------------------------------------------------
@pytest.mark.parametrize("message, cls", [("panda", lcmt_panda_status), ("iiwa", lcmt_iiwa_status)])
def test_batch_codec_is_lcms_encoding(message, cls):
    codec = StatusCodec(message, 3)
    rng = np.random.default_rng(1)
    q, v, tc, tm = (rng.normal(size=(4, 3)) for _ in range(4))
    data = codec.encode([10, 20, 30, 40], q, v, tc, tm)
    decoded = [cls.decode(d) for d in data]
    sign = -1.0 if message == "iiwa" else 1.0
    fields = (
        ("joint_torque_commanded", "joint_torque_measured")
        if message == "iiwa"
        else (
            "joint_torque_desired",
            "joint_torque",
        )
    )
    assert [d.utime for d in decoded] == [10, 20, 30, 40] and decoded[0].num_joints == 3
    np.testing.assert_array_equal([getattr(d, fields[0]) for d in decoded], sign * tc)
    np.testing.assert_array_equal([getattr(d, fields[1]) for d in decoded], sign * tm)
    assert data[0] == decoded[0].encode()  # byte for byte what LCM's own encoder writes
    utime, position, velocity, torque = codec.arrays(codec.decode(data), "commanded")
    np.testing.assert_array_equal(torque, tc)
    np.testing.assert_array_equal(velocity, v)


def test_a_badly_cut_batch_is_refused_naming_the_message():
    codec = StatusCodec("panda", 3)
    m0, m1 = codec.encode([10, 20], np.zeros((2, 3)), np.zeros((2, 3)), np.zeros((2, 3)))
    size = codec.size
    for batch, k, length in (
        ([m0 + m1, b""], 0, 2 * size),  # the right bytes, wrongly split
        ([m0, m1[:-3]], 1, size - 3),  # truncated
        ([m0, m1 + b"x"], 1, size + 1),
    ):
        with pytest.raises(ValueError) as e:
            codec.decode(batch)
        assert str(e.value) == (
            f"message {k} of the batch is {length} bytes, not {size} (one lcmt_panda_status "
            "with 3 joints)"
        )
    assert len(codec.decode([])) == 0 and len(codec.decode([m0, m1])) == 2


def test_joint_maps_by_name_by_actuator_order_and_as_given(plant):
    sys.path.insert(0, str(ROOT / "examples"))
    try:
        import panda_real_data

        panda = panda_real_data.panda_plant()
    except FileNotFoundError:
        pytest.skip("needs example-robot-data's panda.urdf")
    finally:
        sys.path.pop(0)
    by_name = JointMap(panda, "panda")
    assert by_name.names == tuple(f"panda_joint{i}" for i in range(1, 8))
    assert by_name.at_rest == ("panda_finger_joint1", "panda_finger_joint2")
    assert by_name.describe().endswith(
        "not in the message, held at rest (q = 0, v = 0, no actuation): panda_finger_joint1, "
        "panda_finger_joint2"
    )
    position = np.arange(7.0)[None, :]
    x, u = by_name.samples(position, position + 10, position + 20)
    np.testing.assert_array_equal(x[0], np.r_[np.arange(7.0), 0, 0, np.arange(7.0) + 10, 0, 0])
    np.testing.assert_array_equal(u[0], np.arange(7.0) + 20)
    arm = JointMap(plant, "iiwa")
    assert arm.names == ("J1", "J2") and arm.how == "in the plant's actuator order"
    swapped = JointMap(plant, "panda", ["J2", "J1"])
    x, u = swapped.samples(np.array([[1.0, 2.0]]), np.array([[3.0, 4.0]]), np.array([[5.0, 6.0]]))
    np.testing.assert_array_equal(x[0], [2.0, 1.0, 4.0, 3.0])
    np.testing.assert_array_equal(u[0], [6.0, 5.0])
    with pytest.raises(ValueError, match=r"^joint_map: no 1-dof joint 'J3' in the plant; its "):
        JointMap(plant, "panda", ["J1", "J3"])
    with pytest.raises(ValueError, match=r"^joint_map names 'J1' more than once$"):
        JointMap(plant, "panda", ["J1", "J1"])
    with pytest.raises(ValueError, match=r"^message must be one of \['iiwa', 'panda'\], got 'ur'"):
        JointMap(plant, "ur")


def test_lcm_urls_are_checked_before_drake_lcm_sees_them(tmp_path):
    assert check_lcm_url("memq://") == "memq://"
    cases = {
        "foo://x": "lcm_url 'foo://x': unknown LCM provider 'foo'; expected memq:// (one "
        "process), udpm://GROUP:PORT?ttl=N (a network) or file:///PATH (an LCM log)",
        f"file://{tmp_path}/missing.lcmlog": f"lcm_url 'file://{tmp_path}/missing.lcmlog': no "
        f"LCM log '{tmp_path}/missing.lcmlog' to read",
        f"file://{tmp_path}/no/x.lcmlog?mode=w": f"lcm_url 'file://{tmp_path}/no/x.lcmlog?mode=w'"
        f": no folder '{tmp_path}/no' to write the log into",
        "file:///x?mode=q": "lcm_url 'file:///x?mode=q': mode must be r, w or a, got 'q'",
    }
    for url, message in cases.items():
        with pytest.raises(ValueError) as e:
            check_lcm_url(url)
        assert str(e.value) == message


def test_a_file_that_is_not_an_lcm_log_is_refused_at_start(tmp_path, capsys):
    """LCM only prints "Failed to read first event from log" and delivers nothing: the
    monitor listened forever (or said "no fault detected" with --exit-when-silent)."""
    from drake_fdi.cli import main

    (tmp_path / "empty.lcmlog").write_bytes(b"")
    (tmp_path / "garbage.lcmlog").write_bytes(b"hello, robot\n")
    np.savez(tmp_path / "log.npz", t=np.zeros(3))
    for name, what in (
        ("empty.lcmlog", "it is empty"),
        ("garbage.lcmlog", "it starts with 0x68656C6C"),
        ("log.npz", "it starts with 0x504B0304"),
    ):
        path = tmp_path / name
        with pytest.raises(ValueError) as e:
            check_lcm_url(f"file://{path}")
        assert str(e.value) == (
            f"lcm_url 'file://{path}': '{path}' is not an LCM log ({what}; an LCM log's "
            "events start with the sync word 0xEDA1DA01)"
        )
    path = tmp_path / "garbage.lcmlog"
    argv = ["monitor", "--lcm-url", f"file://{path}", "--out", tmp_path / "rec"]
    assert main([*map(str, argv), "--exit-when-silent", "0.1"]) == 2
    captured = capsys.readouterr()
    assert captured.out == "" and captured.err == (
        f"drake-fdi: error: --lcm-url 'file://{path}': '{path}' is not an LCM log (it starts "
        "with 0x68656C6C; an LCM log's events start with the sync word 0xEDA1DA01)\n"
    )
    assert not (tmp_path / "rec").exists()
    # a log that LCM wrote passes (its first event's sync word)
    written = tmp_path / "real.lcmlog"
    lcm = DrakeLcm(f"file://{written}?mode=w")
    lcm.Publish("X", b"\x00")
    del lcm
    assert check_lcm_url(f"file://{written}") == f"file://{written}"


def test_options_are_checked(plant):
    for options, message in (
        ({"gap": 1.0}, "gap must be a finite number > 1, got 1.0"),
        ({"max_batch": 0}, "max_batch must be an integer >= 1, got 0"),
        ({"stale_after": -1}, "stale_after must be > 0, got -1"),
        ({"sample_period": 0}, "sample_period must be > 0, got 0"),
    ):
        with pytest.raises(ValueError) as e:
            StreamConfig(**options).validate()
        assert str(e.value) == message
    with pytest.raises(ValueError, match=r"^torque must be one of \('commanded', 'measured', 'co"):
        monitor_of(plant, torque="estimated")
    with pytest.raises(ValueError, match=r"^publish must be an LCM channel name"):
        monitor_of(plant, publish="FDI STATUS")
    monitor = monitor_of(plant)
    monitor.close()
    with pytest.raises(ValueError, match=r"^the LiveMonitor is closed$"):
        monitor.process()


def test_the_configs_window_and_detection_period_hold_unless_given(plant):
    from drake_fdi import DetectorConfig, MonitorConfig

    config = MonitorConfig(window=2.0, detector=DetectorConfig(sample_period=1 / 64))
    monitor = monitor_of(plant, config=config)
    assert (monitor.kernel.window, monitor.kernel.detector_period) == (2.0, 1 / 64)
    monitor.close()
    monitor = monitor_of(plant, config=config, window=0.5, detection_period=1 / 32)
    assert (monitor.kernel.window, monitor.kernel.detector_period) == (0.5, 1 / 32)
    monitor.close()
    monitor = monitor_of(plant)
    assert (monitor.kernel.window, monitor.kernel.detector_period) == (1.0, 1 / 128)
    monitor.close()


def test_an_empty_record_folder_is_refused_as_every_command_refuses_it(
    plant, tmp_path, monkeypatch, capsys
):
    from drake_fdi.cli import main

    monkeypatch.chdir(tmp_path)  # Path("") is the current folder: nothing may land there
    assert main(["monitor", "--lcm-url", "memq://", "--out", ""]) == 2
    assert capsys.readouterr().err == "drake-fdi: error: --out must name a folder, got ''\n"
    with pytest.raises(ValueError) as e:
        monitor_of(plant, record="")
    assert str(e.value) == "record must name a folder, got ''"
    assert list(tmp_path.iterdir()) == []


def test_a_threshold_that_would_mask_any_fault_is_refused(tmp_path, capsys):
    from drake_fdi.cli import main

    for command in ("monitor", "analyze"):
        extra = ["--lcm-url", "memq://"] if command == "monitor" else [str(tmp_path / "x.csv")]
        argv = [command, *extra, "--threshold", "1e300", "--out", str(tmp_path / "o")]
        assert main(argv) == 2
        assert capsys.readouterr().err == (
            "drake-fdi: error: --threshold must be in (0, 1e+06], got '1e300'\n"
        )


# -- across processes, through an LCM log ---------------------------------------------
def drake_fdi(*args, timeout=120):
    return subprocess.run(
        [sys.executable, "-m", "drake_fdi.cli", *map(str, args)],
        capture_output=True,
        text=True,
        timeout=timeout,
    )


@pytest.mark.sim
def test_play_then_monitor_in_another_process_through_an_lcm_log(plant, faulty, tmp_path):
    from synthetic_logs import write_csv

    log = write_csv(
        tmp_path / "nominal.csv",
        faulty.time,
        np.hstack([faulty.position, faulty.velocity]),
        faulty.commanded,
    )
    lcmlog = tmp_path / "arm.lcmlog"
    played = drake_fdi(
        "play", log, "--lcm-url", f"file://{lcmlog}?mode=w", "--rate", "max", "--channel", "ARM"
    )
    assert played.returncode == 0, played.stderr
    assert played.stdout.splitlines()[-1].startswith(
        "published 6000 messages (5.999 s of the log) in "
    )
    out = tmp_path / "rec"
    watched = drake_fdi(
        "monitor", "--lcm-url", f"file://{lcmlog}", "--channel", "ARM", "--threshold", "0.05",
        "--out", out, "--exit-when-silent", "1", "--publish", "FDI",
    )  # fmt: skip
    assert watched.returncode == 0, watched.stderr
    lines = watched.stdout.splitlines()
    saved = Diagnosis.from_dict(json.loads((out / "diagnosis.json").read_text())["diagnosis"])
    assert saved.isolated_faults.keys() == {"J2-f2"} and ONSET < saved.detection_time < ONSET + 0.5
    assert any(line.endswith(saved.summary()) and line.startswith("t = ") for line in lines)
    same_verdict(saved, analysis_of_record(plant, out))
    offline = next(line for line in lines if line.startswith("offline: "))
    assert offline == (
        f"offline: drake-fdi analyze {out}/log.csv --out {out}/analysis --threshold 0.05 "
        "--skip-invalid"
    )


# -- the real Panda run -----------------------------------------------------------------
@pytest.fixture(scope="module")
def commissioned():
    """The shared Panda run, an identified model (on t < 10.5 s) and a threshold
    calibrated on held-out nominal data (10.5 s ≤ t < 14 s, before the onset)."""
    sys.path.insert(0, str(ROOT / "examples"))
    try:
        import panda_real_data

        panda_real_data.find_panda_urdf()
    except FileNotFoundError:
        pytest.skip("needs example-robot-data's panda.urdf")
    finally:
        sys.path.pop(0)
    if not (DATA / "time.txt").is_file():
        pytest.skip(f"no Panda data at {DATA} (the shared data folder beside the checkout)")
    import drake_fdi
    from drake_fdi.calibration import calibrate_threshold

    plant, t, x, tau, friction = panda_real_data.panda_log(DATA)
    train, held_out = t < 10.5, (t >= 10.5) & (t < 14.0)
    model = drake_fdi.identify_energy_model(
        plant, t[train], x[train], tau[train], friction=friction, stride=40,
        regularization=tuple(np.logspace(-2, 4, 7)),
    )  # fmt: skip
    # 3.5 s of held-out data are 3 windows: too little for a false-alarm rate's tail
    # (2 degrees of freedom, a floor of 2.79 J); the margin rule, as docs/live.md says
    calibration = calibrate_threshold(
        plant, t[held_out] - t[held_out][0], x[held_out], tau[held_out], model=model, margin=1.5
    )
    return plant, model, calibration


PANDA_ONSET = 14.0


def panda_monitor(commissioned, **kwargs):
    plant, model, calibration = commissioned
    return LiveMonitor(plant, model, threshold=calibration, message="panda", **kwargs)


@pytest.mark.sim  # not a simulation: the identification costs ~20 s, not for the fast lane
@pytest.mark.parametrize("injected", [False, True])
def test_the_real_panda_run_with_an_injected_loss_is_detected_after_the_onset(
    commissioned, injected, tmp_path
):
    from drake_fdi.player import parse_injection, read_recording

    recording = read_recording(DATA)
    if injected:
        fault = parse_injection(
            f"efficiency:joint=3:magnitude=0.1:start={PANDA_ONSET}", recording.joint_names
        )
        recording = fault.apply(recording)
    lcm = DrakeLcm("memq://")
    printed = []
    monitor = panda_monitor(commissioned, record=tmp_path / "rec", report=printed.append)
    monitor.subscribe(lcm)
    play(recording, lcm, rate=None)
    while monitor.poll(lcm, 0.0):
        pass
    live = monitor.close()
    verdicts = [p for p in printed if p.startswith("t = ") and "fault detected at" in p]
    if not injected:
        assert not live.detected and not verdicts
        return
    assert PANDA_ONSET < live.detection_time < PANDA_ONSET + 4.0
    assert live.status == Status.ISOLATED and live.isolated_faults.keys() == {"panda_joint4-f2"}
    assert live.isolated_faults["panda_joint4-f2"] == pytest.approx(0.1, abs=0.02)
    assert float(verdicts[0].split()[2]) > PANDA_ONSET  # "t = 16.9... s: fault detected"
    # the kernel fed the received samples one at a time (what any batching must give)
    same_verdict(live, kernel_on_record(commissioned, tmp_path / "rec", batch=1))


def kernel_on_record(commissioned, folder, *, batch):
    from drake_fdi.offline import monitor_of_log

    plant, model, calibration = commissioned
    t, x, u, _ = load_log(folder / "log.csv", plant)
    kernel = monitor_of_log(plant, model=model, threshold=calibration)
    state = kernel.initial_state()
    for k in range(0, len(t), batch):
        kernel.update(state, t[k : k + batch], x[k : k + batch], u[k : k + batch])
    return kernel.diagnosis(state)


@pytest.mark.sim
def test_the_real_panda_runs_live_verdict_equals_analyze_log(commissioned, tmp_path):
    from drake_fdi.player import parse_injection, read_recording

    recording = read_recording(DATA)
    fault = parse_injection(f"efficiency:joint=3:magnitude=0.1:start={PANDA_ONSET}")
    from drake_fdi.lcm_messages import StatusCodec
    from drake_fdi.player import utimes

    stamps = utimes(fault.apply(recording))
    data = StatusCodec("panda", 7).encode(
        stamps, recording.position, recording.velocity, fault.apply(recording).commanded
    )
    monitor = panda_monitor(commissioned, record=tmp_path / "rec")
    feed(monitor, data, chunks=(64,))
    live = monitor.close()
    plant, model, calibration = commissioned
    t, x, u, _ = load_log(tmp_path / "rec" / "log.csv", plant)
    offline = analyze_log(plant, t, x, u, model=model, threshold=calibration, invalid="skip")
    same_verdict(live, offline.diagnosis)


@pytest.mark.sim
def test_panda_play_then_monitor_across_processes(commissioned, tmp_path):
    from drake_fdi.model import EnergyModel

    plant, model, calibration = commissioned
    model.save(tmp_path / "model.json")
    sys.path.insert(0, str(ROOT / "examples"))
    import panda_real_data

    sys.path.pop(0)
    EnergyModel.load(tmp_path / "model.json", panda_real_data.panda_plant())  # loads back
    calibration.save(tmp_path / "calibration.json")
    lcmlog = tmp_path / "panda.lcmlog"
    played = drake_fdi(
        "play", DATA, "--lcm-url", f"file://{lcmlog}?mode=w", "--rate", "max",
        "--inject", f"efficiency:joint=3:magnitude=0.1:start={PANDA_ONSET}",
    )  # fmt: skip
    assert played.returncode == 0, played.stderr
    urdf = panda_real_data.find_panda_urdf()
    watched = drake_fdi(
        "monitor", "--urdf", urdf, "--model", tmp_path / "model.json", "--threshold",
        tmp_path / "calibration.json", "--lcm-url", f"file://{lcmlog}", "--out",
        tmp_path / "rec", "--exit-when-silent", "1",
    )  # fmt: skip
    assert watched.returncode == 0, watched.stderr
    detections = [
        line
        for line in watched.stdout.splitlines()
        if line.startswith("t = ") and "fault detected at" in line
    ]
    assert detections and float(detections[0].split()[2]) > PANDA_ONSET
    saved = json.loads((tmp_path / "rec" / "diagnosis.json").read_text())["diagnosis"]
    assert PANDA_ONSET < saved["detection_time"] < PANDA_ONSET + 4.0
