"""The campaign folder: one campaign at a time (the lock), records that are never mixed,
half-written or corrupt records rejected and redone, retries of failed runs, full disks;
run through an in-process executor (no simulation)."""

import errno
import json
import os
import shutil
import socket
from pathlib import Path

import pytest
from campaign_fakes import SHORT, fake_run, inline

from drake_fdi._outputs import write_atomically
from drake_fdi.campaign import RunRecord, loads_campaign, run_campaign
from drake_fdi.campaign.config import campaign_identity
from drake_fdi.campaign.folder import LOCK, CampaignFolder
from drake_fdi.cli import main

DATA = Path(__file__).resolve().parent / "data"


def notes():
    lines = []
    return lines, lines.append


def records(folder: Path) -> list:
    return [RunRecord.from_json(p.read_text()) for p in sorted((folder / "runs").glob("*.json"))]


def test_write_atomically_leaves_nothing_on_a_full_disk(tmp_path, monkeypatch):
    target = tmp_path / "run-00001.json"
    write_atomically(target, "old")

    def full(fd):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(os, "fsync", full)
    with pytest.raises(OSError, match="No space left on device"):
        write_atomically(target, "new")
    assert target.read_text() == "old"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run-00001.json"]


def test_a_second_writer_is_refused_naming_the_holder(tmp_path):
    lines, notify = notes()
    with CampaignFolder(tmp_path / "out", "aaaa", notify=notify):
        holder = json.loads((tmp_path / "out" / LOCK).read_text())
        assert holder["pid"] == os.getpid() and holder["host"] == socket.gethostname()
        with pytest.raises(ValueError) as refused:
            CampaignFolder(tmp_path / "out", "bbbb", notify=notify).lock()
        assert str(refused.value) == (
            f"--out {str(tmp_path / 'out')!r}: another campaign is writing here (pid "
            f"{os.getpid()} on {socket.gethostname()}, since {holder['started']}, campaign "
            "aaaa); wait for it to end, or use another --out"
        )
    assert not (tmp_path / "out" / LOCK).exists()  # released
    with CampaignFolder(tmp_path / "out", "bbbb", notify=notify):
        pass
    assert lines == []


def dead_pid() -> int:
    return int(Path("/proc/sys/kernel/pid_max").read_text()) + 1  # never a live process


def test_a_stale_lock_is_taken_over_and_another_hosts_refused(tmp_path):
    out = tmp_path / "out"
    (out / "runs").mkdir(parents=True)
    stale = {"pid": dead_pid(), "host": socket.gethostname(), "started": "2024-01-01T00:00:00"}
    (out / LOCK).write_text(json.dumps(stale))
    lines, notify = notes()
    with CampaignFolder(out, "aaaa", notify=notify):
        assert json.loads((out / LOCK).read_text())["pid"] == os.getpid()
    assert lines == [
        f"campaign: taking over the stale lock of pid {dead_pid()} on "
        f"{socket.gethostname()}, since 2024-01-01T00:00:00, which is gone"
    ]
    (out / LOCK).write_text(json.dumps(dict(stale, host="elsewhere", pid=7)))
    with pytest.raises(ValueError) as refused:
        CampaignFolder(out, "aaaa", notify=notify).lock()
    assert str(refused.value) == (
        f"--out {str(out)!r}: {LOCK} is held by pid 7 on elsewhere, since "
        "2024-01-01T00:00:00, on another host: this host cannot tell whether that campaign "
        f"still runs; if it does not, remove {str(out / LOCK)!r}"
    )
    assert (out / LOCK).exists()  # not ours to remove


def test_an_unreadable_lock_is_refused_saying_so_and_how_to_remove_it(tmp_path):
    """Its content is all that says which host holds it: nobody may take it over."""
    import fcntl

    out = tmp_path / "out"
    (out / "runs").mkdir(parents=True)
    lines, notify = notes()
    for content, why in (
        (b"\x00\x17{not json", "not JSON"),
        (b"[1, 2]\n", "not a lock record"),
        (b'{"pid": 7}\n', "not a lock record"),
    ):
        (out / LOCK).write_bytes(content)
        with pytest.raises(ValueError) as refused:
            CampaignFolder(out, "aaaa", notify=notify).lock()
        assert str(refused.value) == (
            f"--out {str(out)!r}: {LOCK} is unreadable ({why}): this host cannot tell which "
            "campaign holds it, on which host, or whether it still runs; if none is writing "
            f"here, remove {str(out / LOCK)!r}"
        )
        assert (out / LOCK).read_bytes() == content  # left as it is
    with open(out / LOCK, "rb") as held:  # held by a live process on this host
        fcntl.flock(held, fcntl.LOCK_EX | fcntl.LOCK_NB)
        with pytest.raises(ValueError) as refused:
            CampaignFolder(out, "aaaa", notify=notify).lock()
    assert str(refused.value) == (
        f"--out {str(out)!r}: another campaign is writing here (its {LOCK} is unreadable: "
        "not a lock record); wait for it to end, or use another --out"
    )
    assert lines == []


def test_records_of_another_campaign_are_never_counted(tmp_path, monkeypatch):
    inline(monkeypatch)
    text = SHORT.format(runs=4)
    other = text.replace("seed: 4", "seed: 5")
    run_campaign(loads_campaign(text), tmp_path / "a", progress=False, config_text=text)
    run_campaign(loads_campaign(other), tmp_path / "b", progress=False, config_text=other)
    mine, theirs = campaign_identity(loads_campaign(text)), campaign_identity(loads_campaign(other))
    assert {r.campaign for r in records(tmp_path / "a")} == {mine}
    # a folder holding only the other campaign's runs is refused whole, untouched
    with pytest.raises(ValueError) as refused:
        run_campaign(loads_campaign(other), tmp_path / "a", progress=False)
    assert str(refused.value) == (
        f"--out {str(tmp_path / 'a')!r}: its runs/ hold 4 run(s) of another campaign "
        f"({mine}; this config is {theirs}: they differ in more than runs); use a new "
        "--out, or remove that folder to start over"
    )
    assert (tmp_path / "a" / "campaign.yaml").read_text() == text
    # a mix (drake_fdi 0.3.0 let two campaigns write into one folder): the other
    # campaign's records are moved aside, reported, and their runs redone
    for name in ("run-00001.json", "run-00003.json"):
        shutil.copy(tmp_path / "b" / "runs" / name, tmp_path / "a" / "runs" / name)
    (tmp_path / "a" / "runs" / "run-00002.json").write_text('{"schema": 1, "index": 2, "sta')
    made = inline(monkeypatch)
    lines = []
    monkeypatch.setattr(
        "drake_fdi.campaign.progress.Progress.warn", lambda self, m: lines.append(m)
    )
    m = run_campaign(loads_campaign(text), tmp_path / "a", progress=False, config_text=text)
    assert made[0].submitted == [1, 2, 3]
    assert lines == [
        "campaign: 2 record(s) of another campaign in runs/ moved to rejected/, not "
        f"counted; their runs are redone (run-00001.json: a record of campaign {theirs}; "
        f"run-00003.json: a record of campaign {theirs})",
        "campaign: 1 unreadable record(s) in runs/ moved to rejected/, not counted; their "
        "runs are redone (run-00002.json: not a JSON run record (Unterminated string "
        "starting at: line 1 column 27 (char 26)))",
    ]
    assert m["runs"] == 4 and {r.campaign for r in records(tmp_path / "a")} == {mine}
    assert sorted(p.name for p in (tmp_path / "a" / "rejected").iterdir()) == [
        "run-00001.json",
        "run-00002.json",
        "run-00003.json",
    ]


def test_corrupt_records_are_reported_and_redone(tmp_path, monkeypatch):
    inline(monkeypatch)
    text = SHORT.format(runs=3)
    out = tmp_path / "out"
    run_campaign(loads_campaign(text), out, progress=False, config_text=text)
    good = json.loads((out / "runs" / "run-00000.json").read_text())
    (out / "runs" / "run-00000.json").write_text(json.dumps(dict(good, fault=[1, 2])))
    (out / "runs" / "run-00001.json").write_text(json.dumps(dict(good, index=7)))
    (out / "runs" / "run-00002.json").write_bytes(b"\x89PNG\r\n\x1a\n")
    (out / "runs" / ".run-00002.json.123.tmp").write_text("{half")  # a write cut short
    lines = []
    monkeypatch.setattr(
        "drake_fdi.campaign.progress.Progress.warn", lambda self, m: lines.append(m)
    )
    made = inline(monkeypatch)
    run_campaign(loads_campaign(text), out, progress=False, config_text=text)
    assert made[0].submitted == [0, 1, 2]
    assert lines[0].startswith(
        "campaign: 3 unreadable record(s) in runs/ moved to rejected/, not counted; their "
        "runs are redone (run-00000.json: fault must be an object or null, got a list; "
        "run-00001.json: holds run 7; run-00002.json: not a JSON run record ("
    )
    assert not list((out / "runs").glob(".*.tmp"))
    assert [r.index for r in records(out)] == [0, 1, 2]


def test_failed_runs_fail_the_command_and_are_retried(tmp_path, monkeypatch, capsys):
    config = tmp_path / "campaign.yaml"
    config.write_text(SHORT.format(runs=4))
    out = tmp_path / "out"
    inline(monkeypatch, run=lambda t, i, b: fake_run(t, i, b, fail=(1, 3)))
    argv = ["campaign", str(config), "--out", str(out), "--workers", "1", "--quiet"]
    with pytest.raises(SystemExit) as status:
        main(argv)
    assert status.value.code == 1
    err = capsys.readouterr().err
    assert err == (
        f"campaign: 2 of 4 runs failed: first error (run 1): SimulationError: boom; all in "
        f"{out / 'metrics.md'} (a rerun retries them; --accept-failures exits 0)\n"
    )
    assert "- run 1: SimulationError: boom\n- run 3: SimulationError: boom" in (
        (out / "metrics.md").read_text()
    )
    # --no-retry keeps them (and --accept-failures exits 0)
    made = inline(monkeypatch)
    assert main([*argv, "--no-retry", "--accept-failures"]) == 0
    assert made == []  # nothing left to run
    # a rerun retries them, says so, and now they succeed
    made = inline(monkeypatch)
    assert main(argv) == 0
    assert made[0].submitted == [1, 3]
    assert "campaign: retrying 2 failed run(s) (1, 3); --no-retry keeps them" in (
        capsys.readouterr().err
    )
    assert json.loads((out / "metrics.json").read_text())["failed"] == 0


def test_a_full_disk_is_one_line_and_leaves_no_temporary_file(tmp_path, monkeypatch, capsys):
    config = tmp_path / "campaign.yaml"
    config.write_text(SHORT.format(runs=3))
    out = tmp_path / "out"
    inline(monkeypatch)
    real = os.fsync

    def fsync(fd):  # the disk fills up as the first record is written
        if os.readlink(f"/proc/self/fd/{fd}").endswith(f".run-00000.json.{os.getpid()}.tmp"):
            raise OSError(errno.ENOSPC, "No space left on device")
        real(fd)

    monkeypatch.setattr(os, "fsync", fsync)
    assert main(["campaign", str(config), "--out", str(out), "--quiet"]) == 2
    assert capsys.readouterr().err == (
        f"drake-fdi: error: --out {str(out)!r}: cannot write runs/run-00000.json: No space "
        "left on device (the runs already written are kept: rerun the same command to "
        "resume)\n"
    )
    assert sorted(p.name for p in out.rglob("*")) == ["campaign.yaml", "runs"]
    monkeypatch.setattr(os, "fsync", real)
    assert main(["campaign", str(config), "--out", str(out), "--quiet"]) == 0


def test_a_folder_of_drake_fdi_0_2_0_resumes(tmp_path, monkeypatch):
    out = tmp_path / "old"
    shutil.copytree(DATA / "campaign_0.2.0", out)
    text = (out / "campaign.yaml").read_text()
    lines = []
    monkeypatch.setattr(
        "drake_fdi.campaign.progress.Progress.warn", lambda self, m: lines.append(m)
    )
    made = inline(monkeypatch)
    one = text.replace("runs: 2", "runs: 1")
    m = run_campaign(loads_campaign(one), out, progress=False, config_text=one)
    assert made == [] and m["runs"] == 1 and m["faulty_runs"] == 1
    assert lines == [
        "campaign: 1 record(s) of drake_fdi 0.2.0 rewritten in the current record schema"
    ]
    (converted,) = records(out)
    assert converted.campaign == campaign_identity(loads_campaign(one))
    assert converted.fault.size == 0.3 and converted.observer_margin is not None
    # another config is refused for it, its campaign.yaml being another campaign's
    shutil.rmtree(out)
    shutil.copytree(DATA / "campaign_0.2.0", out)
    other = one.replace("seed: 4", "seed: 5")
    with pytest.raises(
        ValueError,
        match=r"its runs/ hold 1 run\(s\) of another campaign \(drake_fdi 0.2.0's, whose "
        r"campaign.yaml differs; this config is \w+: they differ in more than runs\)",
    ):
        run_campaign(loads_campaign(other), out, progress=False, config_text=other)
    (out / "campaign.yaml").write_bytes(b"\x00\x01binary")
    with pytest.raises(ValueError) as unreadable:
        run_campaign(loads_campaign(one), out, progress=False, config_text=one)
    assert str(unreadable.value).startswith(
        f"--out {str(out)!r}: its runs/ hold records of drake_fdi 0.2.0 and its "
        f"campaign.yaml cannot be read ({out / 'campaign.yaml'}: not YAML text"
    )
