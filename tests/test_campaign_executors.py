"""Every wait of a campaign on something outside the process has a bound and a message:
a scheduler address where no Dask scheduler answers, a scheduler without workers, a run
far slower than the others; and progress shows in a log without a TTY."""

import io
import logging
import socket
import threading
import time

import pytest
from campaign_fakes import SHORT, InlineExecutor, fake_run

from drake_fdi.campaign import loads_campaign, run_campaign
from drake_fdi.campaign.executors import probe_scheduler
from drake_fdi.campaign.progress import Progress
from drake_fdi.campaign.records import RunRecord
from drake_fdi.cli import main


class Server:
    """A TCP server on 127.0.0.1 that accepts and then answers ``reply(request)`` (or
    never, for None); stops by itself after 30 s at the latest."""

    def __init__(self, reply=None):
        self.sock = socket.socket()
        self.sock.bind(("127.0.0.1", 0))
        self.sock.listen(4)
        self.sock.settimeout(30)
        self.port = self.sock.getsockname()[1]
        self.reply = reply
        self.connections = []
        threading.Thread(target=self.serve, daemon=True).start()

    def serve(self):
        try:
            conn, _ = self.sock.accept()
        except OSError:
            return
        self.connections.append(conn)
        if self.reply is None:
            return  # accepted, never answers
        conn.settimeout(10)
        try:
            request = conn.recv(1024)
            conn.sendall(self.reply(request))
        except OSError:
            pass

    def close(self):
        for conn in self.connections:
            conn.close()
        self.sock.close()


@pytest.fixture
def server():
    made = []

    def make(reply=None):
        made.append(Server(reply))
        return made[-1]

    yield make
    for s in made:
        s.close()


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_a_tcp_server_that_never_answers_is_no_scheduler(server):
    silent = server()
    start = time.monotonic()
    with pytest.raises(ValueError) as e:
        probe_scheduler(f"tcp://127.0.0.1:{silent.port}", timeout=1.0)
    assert time.monotonic() - start < 2.0
    assert str(e.value) == (
        f"--scheduler tcp://127.0.0.1:{silent.port}: something accepted the connection but "
        "said nothing in 1 s: not a Dask scheduler (or a hung one)"
    )


def test_the_cli_gives_up_on_a_silent_scheduler_in_one_line(server, tmp_path, capsys):
    silent = server()
    config = tmp_path / "campaign.yaml"
    config.write_text(SHORT.format(runs=2))
    address = f"tcp://127.0.0.1:{silent.port}"
    argv = ["campaign", str(config), "--out", str(tmp_path / "out"), "--scheduler", address]
    start = time.monotonic()
    assert main([*argv, "--connect-timeout", "1"]) == 2
    assert time.monotonic() - start < 10.0
    assert capsys.readouterr().err == (
        f"campaign: connecting to {address} (up to 1 s)\n"  # a word while it waits
        f"drake-fdi: error: --scheduler {address}: something accepted the connection but "
        "said nothing in 1 s: not a Dask scheduler (or a hung one)\n"
    )
    assert not (tmp_path / "out" / "campaign.lock").exists()


def test_an_http_server_is_no_scheduler(server):
    http = server(lambda request: b"HTTP/1.0 200 OK\r\nContent-Length: 0\r\n\r\n")
    with pytest.raises(ValueError) as e:
        probe_scheduler(f"127.0.0.1:{http.port}", timeout=1.0)
    assert str(e.value) == (
        f"--scheduler 127.0.0.1:{http.port}: an HTTP server answered (HTTP/1.0 200 OK), not "
        "a Dask scheduler (a dashboard's port? a scheduler listens on 8786 by default)"
    )


def test_nothing_listening_and_bad_addresses_are_said(server):
    port = free_port()
    with pytest.raises(ValueError) as e:
        probe_scheduler(f"tcp://127.0.0.1:{port}", timeout=1.0)
    assert str(e.value) == (
        f"--scheduler tcp://127.0.0.1:{port}: nothing listens there (connection refused); "
        "start a scheduler (dask scheduler) or check the address"
    )
    with pytest.raises(ValueError, match=r"^--scheduler tcp://127.0.0.1: expected tcp://HOST"):
        probe_scheduler("tcp://127.0.0.1", timeout=2.0)
    other = server(lambda request: b"\x00" * 3 + b"garbage")
    with pytest.raises(ValueError, match=r"something that is not a Dask scheduler answered"):
        probe_scheduler(f"tcp://127.0.0.1:{other.port}", timeout=1.0)
    probe_scheduler("tls://127.0.0.1:1", timeout=2.0)  # not probed: TLS speaks second


def test_progress_prints_without_a_tty_every_5_percent_and_every_30_s(monkeypatch):
    clock = [0.0]
    monkeypatch.setattr("drake_fdi.campaign.progress.time.monotonic", lambda: clock[0])
    stream = io.StringIO()
    progress = Progress(100, 0, stream=stream)
    ok = RunRecord(index=0, status="ok")
    for _ in range(4):
        progress.update(ok)
    assert stream.getvalue() == ""
    progress.update(ok)  # 5 %
    assert stream.getvalue() == "campaign: 5/100 runs (0 failed), 0 s, ETA 0 s\n"
    clock[0] = 29.0
    progress.tick()
    assert stream.getvalue().count("\n") == 1
    clock[0] = 31.0
    progress.tick()  # nothing completed for 30 s: a heartbeat
    assert stream.getvalue().splitlines()[-1] == "campaign: 5/100 runs (0 failed), 31 s, ETA 589 s"
    quiet = io.StringIO()
    silent = Progress(100, 0, stream=quiet, show=False)
    silent.update(ok)
    silent.warn("campaign: a warning")
    assert quiet.getvalue() == "campaign: a warning\n"


class Stuck(InlineExecutor):
    """Runs complete quickly, except run 3, which stays in flight; a scheduler whose
    workers are gone after the first runs."""

    def __init__(self, *, workers=1, hang=3):
        super().__init__(fake_run, workers=workers)
        self.hang, self.since = hang, time.monotonic() - 100.0

    def poll(self, timeout):
        if self.todo == [self.hang]:
            time.sleep(0.01)
            return []
        if self.todo and self.todo[0] == self.hang:
            self.todo.append(self.todo.pop(0))
        return super().poll(timeout)

    def in_flight(self):
        return {self.hang: self.since} if self.hang in self.todo else {}


def test_a_slow_run_and_a_scheduler_without_workers_are_reported(tmp_path, monkeypatch):
    text = SHORT.format(runs=5)
    lines = []
    monkeypatch.setattr(
        "drake_fdi.campaign.progress.Progress.warn", lambda self, m: lines.append(m)
    )
    monkeypatch.setattr("drake_fdi.campaign.run.NO_WORKERS_NOTICE", 0.2)
    stuck = Stuck(workers=0)
    monkeypatch.setattr("drake_fdi.campaign.run.open_executor", lambda **kw: stuck)
    with pytest.raises(ValueError) as e:
        run_campaign(
            loads_campaign(text),
            tmp_path / "out",
            scheduler="tcp://127.0.0.1:1",
            progress=False,
            config_text=text,
            no_workers_timeout=0.5,
        )
    assert str(e.value) == (
        "--scheduler tcp://127.0.0.1:1: no workers for 0.5 s (--no-workers-timeout); 4 of 5 "
        "runs done (rerun to resume)"
    )
    assert lines == [
        "campaign: run 3 has been running for 100 s, 67x the estimate (1.5 s): its worker "
        "may be stuck or overloaded (the campaign keeps waiting for it)",
        "campaign: the test's process has had no workers for 0.2 s; waiting for some (dask "
        "worker tcp://127.0.0.1:1), for at most 0.5 s (--no-workers-timeout)",
    ]
    assert stuck.closed


@pytest.mark.sim  # Dask starts a helper process
def test_a_live_scheduler_without_workers_is_said_and_bounded(tmp_path, monkeypatch):
    distributed = pytest.importorskip("dask.distributed")
    lines = []
    monkeypatch.setattr(
        "drake_fdi.campaign.progress.Progress.warn", lambda self, m: lines.append(m)
    )
    monkeypatch.setattr("drake_fdi.campaign.run.NO_WORKERS_NOTICE", 0.5)
    with distributed.LocalCluster(
        n_workers=0, processes=False, protocol="tcp://", host="127.0.0.1", dashboard_address=":0"
    ) as cluster:
        address = cluster.scheduler_address
        probe_scheduler(address, timeout=5.0)  # a Dask scheduler passes the probe
        text = SHORT.format(runs=2)
        with pytest.raises(ValueError) as e:
            run_campaign(
                loads_campaign(text),
                tmp_path / "out",
                scheduler=address,
                progress=False,
                config_text=text,
                no_workers_timeout=2.0,
            )
    assert str(e.value) == (
        f"--scheduler {address}: no workers for 2 s (--no-workers-timeout); 0 of 2 runs "
        "done (rerun to resume)"
    )
    assert lines == [
        f"campaign: connecting to {address} (up to 30 s)",
        f"campaign: the Dask scheduler at {address} has had no workers for 0.5 s; waiting "
        f"for some (dask worker {address}), for at most 2 s (--no-workers-timeout)",
    ]
    assert not (tmp_path / "out" / "campaign.lock").exists()


def test_the_local_cluster_serves_no_dashboard_unless_asked(tmp_path, monkeypatch):
    """Dask's dashboard takes port 8787 ("Port 8787 is already in use" when another job
    holds it): a campaign's local cluster asks for none (a free port, ":0") unless
    --dashboard asks for one."""
    import dask.distributed

    from drake_fdi.campaign.executors import open_executor

    made = []

    class Cluster:  # records what the campaign asks of LocalCluster, starts nothing
        def __init__(self, **kwargs):
            made.append(kwargs)

    monkeypatch.setattr(dask.distributed, "LocalCluster", Cluster)
    monkeypatch.setattr(dask.distributed, "Client", lambda cluster: object())
    monkeypatch.setattr(dask.distributed, "as_completed", lambda: None)
    for dashboard in (None, ":8787"):
        open_executor(
            workers=1, scheduler=None, connect_timeout=1.0, notify=print, dashboard=dashboard
        )
    # None would be distributed's own default, 8787 (measured: "Port 8787 is already in
    # use" whenever another job holds it); ":0" is a free port of the cluster's own
    assert [m["dashboard_address"] for m in made] == [":0", ":8787"]
    # a worker's heartbeat meeting the closing scheduler logs an ERROR traceback at the
    # end of every campaign: the workers' logs say only what is critical
    assert {m["silence_logs"] for m in made} == {logging.CRITICAL}
    seen = {}

    def run(config, out, **options):
        seen.update(options)
        raise ValueError("stop here")

    monkeypatch.setattr("drake_fdi.campaign.run_campaign", run)
    config = tmp_path / "campaign.yaml"
    config.write_text(SHORT.format(runs=2))
    argv = ["campaign", str(config), "--out", str(tmp_path / "out")]
    assert main(argv) == 2 and seen["dashboard"] is None
    assert main([*argv, "--dashboard", ":8787"]) == 2 and seen["dashboard"] == ":8787"
