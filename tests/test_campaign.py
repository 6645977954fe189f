"""Campaigns end to end (issue 10, 21): on Dask and on the process pool, reproducible,
resumable after kill -9, one campaign per folder, failed runs said in the exit status."""

import json
import os
import signal
import socket
import subprocess
import sys
import time

import pytest
from campaign_fakes import SHORT

from drake_fdi.campaign import (
    EXAMPLE_CONFIG,
    RunRecord,
    loads_campaign,
    run_campaign,
    run_spec,
    simulate_run,
)
from drake_fdi.campaign.config import campaign_identity
from drake_fdi.metrics import confusion_label


def records(folder):
    return [RunRecord.from_json(p.read_text()) for p in sorted((folder / "runs").glob("*.json"))]


@pytest.mark.sim
def test_runs_are_reproducible_across_processes():
    text = EXAMPLE_CONFIG.replace("duration: 20.0", "duration: 1.0").replace(
        "onset: [5.0, 15.0]", "onset: [0.2, 0.6]"
    )
    config = loads_campaign(text)
    here = simulate_run(text, 3)
    code = (
        "import sys\nfrom drake_fdi.campaign import simulate_run\n"
        "print(simulate_run(sys.stdin.read(), 3).to_json())"
    )
    there = RunRecord.from_json(
        subprocess.run(
            [sys.executable, "-c", code], input=text, text=True, capture_output=True, check=True
        ).stdout
    )
    assert here.status == there.status == "ok"
    assert here.residual == there.residual and here.seed == there.seed
    assert here.campaign == there.campaign != ""
    assert run_spec(config, 3).seed == here.seed != run_spec(config, 4).seed
    assert RunRecord.from_json(here.to_json()) == here


@pytest.mark.sim
def test_dask_campaign_of_short_runs_records_failures_and_metrics(tmp_path):
    pytest.importorskip("dask.distributed")
    text = SHORT.format(runs=4)
    config = loads_campaign(text)
    m = run_campaign(config, tmp_path / "camp", workers=1, progress=False, config_text=text)
    assert m["runs"] == 4 and m["failed"] == 0
    for name in ("metrics.json", "metrics.md", "roc.png", "delays.png", "confusion.png"):
        assert (tmp_path / "camp" / name).stat().st_size > 100
    faulty = [r for r in records(tmp_path / "camp") if r.fault]
    assert faulty and all(confusion_label(r) == r.fault.label for r in faulty)
    assert not (tmp_path / "camp" / "campaign.lock").exists()
    # A run that fails (a resistance too stiff to simulate) is recorded with its error.
    failing = (
        SHORT.format(runs=2)
        .replace("{efficiency: [0.3, 0.3]}", "{resistance: [1.0e6, 1.0e6]}")
        .replace("nominal_share: 0.5", "nominal_share: 0.0")
    )
    m = run_campaign(
        loads_campaign(failing), tmp_path / "fail", workers=1, progress=False, config_text=failing
    )
    assert m["failed"] == 2 and m["errors"][0]["error"].startswith("SimulationError: ")


@pytest.mark.sim
def test_the_process_pool_runs_a_campaign_without_dask(tmp_path, monkeypatch, capsys):
    monkeypatch.setitem(sys.modules, "dask.distributed", None)  # import fails
    text = SHORT.format(runs=2)
    m = run_campaign(loads_campaign(text), tmp_path, workers=1, progress=False, config_text=text)
    assert m["runs"] == 2 and m["failed"] == 0
    assert (
        "campaign: Dask is not installed (pip install 'drake_fdi[campaign]'); running on a "
        "local process pool\n" in capsys.readouterr().err
    )


def cli(config, out, *extra):
    return [
        sys.executable,
        "-m",
        "drake_fdi.cli",
        "campaign",
        str(config),
        "--out",
        str(out),
        "--workers",
        "2",
        *extra,
    ]


@pytest.mark.sim
def test_campaign_resumes_after_kill_9(tmp_path):
    pytest.importorskip("dask.distributed")
    config = tmp_path / "campaign.yaml"
    config.write_text(
        SHORT.format(runs=20)
        .replace("duration: 1.5", "duration: 0.6")
        .replace("onset: [0.3, 0.5]", "onset: [0.2, 0.3]")
    )
    out = tmp_path / "out"
    argv = cli(config, out, "--quiet")
    first = subprocess.Popen(
        argv, start_new_session=True, stderr=subprocess.DEVNULL, stdout=subprocess.DEVNULL
    )
    deadline = time.time() + 120
    while time.time() < deadline and len(list((out / "runs").glob("run-*.json"))) < 4:
        time.sleep(0.2)
    os.killpg(first.pid, signal.SIGKILL)
    first.wait()
    partial = sorted((out / "runs").glob("run-*.json"))
    assert 4 <= len(partial) < 20
    # what a write cut short would leave: a temporary file, a record half written
    (out / "runs" / f".run-00019.json.{first.pid}.tmp").write_text('{"schema": 1, "ind')
    partial[0].write_text(partial[0].read_text()[:100])
    result = subprocess.run(argv, capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stderr
    lines = result.stderr.splitlines()
    assert lines[0].startswith(
        f"campaign: taking over the stale lock of pid {first.pid} on {socket.gethostname()}, "
    )
    assert lines[1].startswith(
        "campaign: 1 unreadable record(s) in runs/ moved to rejected/, not counted; their "
        f"runs are redone ({partial[0].name}: not a JSON run record ("
    )
    runs = records(out)  # every one reads
    assert [r.index for r in runs] == list(range(20))  # all there, none twice
    assert not list((out / "runs").glob(".*.tmp"))
    assert json.loads((out / "metrics.json").read_text())["runs"] == 20


@pytest.mark.sim
def test_two_campaigns_on_one_folder_the_second_is_refused(tmp_path):
    pytest.importorskip("dask.distributed")
    text = SHORT.format(runs=6)
    first_config, second_config = tmp_path / "a.yaml", tmp_path / "b.yaml"
    first_config.write_text(text)
    second_config.write_text(text.replace("seed: 4", "seed: 5"))  # differs only in seed
    out = tmp_path / "out"
    first = subprocess.Popen(
        cli(first_config, out, "--quiet"), stderr=subprocess.PIPE, stdout=subprocess.DEVNULL
    )
    deadline = time.time() + 60
    while time.time() < deadline and not (out / "campaign.lock").exists():
        time.sleep(0.05)
    second = subprocess.run(
        cli(second_config, out, "--quiet"), capture_output=True, text=True, timeout=120
    )
    assert first.wait(timeout=300) == 0, first.stderr.read()
    first.stderr.close()
    assert second.returncode == 2
    (line,) = second.stderr.splitlines()
    assert line.startswith(
        f"drake-fdi: error: --out {str(out)!r}: another campaign is writing here (pid "
        f"{first.pid} on {socket.gethostname()}, since "
    )
    assert line.endswith("; wait for it to end, or use another --out")
    # the folder holds the first campaign's runs alone; the second is refused later too
    identity = campaign_identity(loads_campaign(text))
    assert {r.campaign for r in records(out)} == {identity} and len(records(out)) == 6
    again = subprocess.run(
        cli(second_config, out, "--quiet"), capture_output=True, text=True, timeout=120
    )
    assert again.returncode == 2
    assert "its runs/ hold 6 run(s) of another campaign" in again.stderr


@pytest.mark.sim
def test_the_cli_exit_status_says_runs_failed(tmp_path):
    config = tmp_path / "campaign.yaml"
    config.write_text(
        SHORT.format(runs=2)
        .replace("{efficiency: [0.3, 0.3]}", "{resistance: [1.0e6, 1.0e6]}")
        .replace("nominal_share: 0.5", "nominal_share: 0.0")
    )
    result = subprocess.run(
        cli(config, tmp_path / "out", "--quiet"), capture_output=True, text=True, timeout=300
    )
    assert result.returncode == 1, result.stderr
    assert result.stdout.startswith("campaign: 2 runs (2 failed);")
    # under load a notice (no workers yet, a slow run) may come first: find the line
    failed = [line for line in result.stderr.splitlines() if "runs failed" in line]
    assert len(failed) == 1, result.stderr
    assert failed[0].startswith(
        "campaign: 2 of 2 runs failed: first error (run 0): SimulationError: the simulation "
        "stopped at t = "
    ), result.stderr
    assert "Traceback" not in result.stderr


def test_failed_runs_do_not_make_the_typical_run_zero_seconds():
    """Three failed runs (records with no wall time) made the median 0 and the slow-run
    watch divided by it: a ZeroDivisionError ended the campaign."""
    from drake_fdi.campaign.records import RunRecord
    from drake_fdi.campaign.run import _Watch

    said = []
    watch = _Watch(expected=0.0, notify=said.append)
    for index in range(3):
        watch.completed(RunRecord(index=index, status="failed", campaign="c", error="boom"))
    assert watch.walls == []
    watch.check({7: -1e6})  # in flight since long ago, typical 0 s: said, not divided
    assert len(said) == 1 and said[0].startswith("campaign: run 7 has been running for ")
    assert said[0].endswith(
        " s, against the estimate of 0 s: its worker may be stuck or overloaded (the "
        "campaign keeps waiting for it)"
    )
