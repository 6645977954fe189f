"""Where a campaign's runs execute: a Dask ``LocalCluster``, an existing Dask scheduler,
or a local process pool when Dask is not installed. Light at import (Dask is imported
when used): :mod:`drake_fdi.parallel` takes its process pool from here.

Every wait on something outside the process has a bound. Connecting to a scheduler
(:func:`probe_scheduler`, then the Dask client in a thread) gives up after
``connect_timeout`` seconds with one line naming the address and what answered there:
nothing (connection refused), an HTTP server, a server that accepts and says nothing.
Dask's own ``Client(timeout=...)`` does not cover that last case: its handshake waits
forever for a reply. While runs are in flight the caller polls (:meth:`Executor.poll`),
so that it can report progress, a scheduler without workers and a run that takes far
longer than the others.
"""

from __future__ import annotations

import contextlib
import logging
import os
import socket
import struct
import threading
import time
import uuid

__all__ = [
    "DaskExecutor",
    "Executor",
    "PoolExecutor",
    "exit_with_parent",
    "open_executor",
    "probe_scheduler",
    "process_pool",
]

#: How long a Dask scheduler may take to greet a new connection before the probe asks it
#: whether it is an HTTP server (s; a scheduler greets at once).
GREETING_WAIT = 2.0

#: Bound on closing a Dask client and cluster (s).
CLOSE_TIMEOUT = 10.0

#: Bound on starting a local cluster (s).
CLUSTER_START_TIMEOUT = 120.0


def exit_with_parent(parent: int, period: float = 0.25) -> None:
    """Worker initializer: the worker ends itself as soon as its parent process is gone
    (a SIGKILLed campaign or ``drake-fdi paper`` must not leave workers simulating on).

    Args:
        parent: the pid of the parent process; the worker ends (``os._exit(1)``) once
            its ``os.getppid()`` differs.
        period: how often (s) a daemon thread of the worker checks.
    """

    def watch():
        while True:
            if os.getppid() != parent:
                os._exit(1)
            time.sleep(period)

    threading.Thread(target=watch, name="exit-with-parent", daemon=True).start()


def process_pool(workers: int):
    """A ProcessPoolExecutor of ``workers`` spawned processes that end with this one.

    Args:
        workers: the number of processes (``max_workers``), ≥ 1; each is started with
            the ``spawn`` method and :func:`exit_with_parent` of this process.
    """
    from concurrent.futures import ProcessPoolExecutor
    from multiprocessing import get_context

    return ProcessPoolExecutor(
        max_workers=workers,
        mp_context=get_context("spawn"),
        initializer=exit_with_parent,
        initargs=(os.getpid(),),
    )


class Executor:
    """Runs ``function(text, index, base)`` for each index, polled by the caller.

    Attributes:
        name: what runs them, for messages ("a local Dask cluster of 2 workers").
    """

    name = ""

    def submit(self, function, text: str, todo, base: str) -> None:
        """Starts ``function(text, index, base)`` for each index of ``todo``; returns at
        once (:meth:`poll` collects the results).

        Args:
            function: a picklable function of (text, index, base) returning a result,
                :func:`~drake_fdi.campaign.worker.simulate_run`.
            text: the campaign's YAML, passed to every call.
            todo: the run indices, an iterable of ints.
            base: the folder relative paths in ``text`` are read from, passed to every
                call (empty: the worker's working folder).
        """
        raise NotImplementedError

    def poll(self, timeout: float) -> list:
        """The (index, result) completed within ``timeout`` s (perhaps none); a result
        is what the function returned, or the exception that ended its worker.

        Args:
            timeout: the longest wait (s) for a run to complete; it returns as soon as
                one has, with every run completed by then.
        """
        raise NotImplementedError

    @property
    def pending(self) -> int:
        raise NotImplementedError

    def workers(self) -> int | None:
        """The workers there are now (None: unknown)."""
        return None

    def in_flight(self) -> dict:
        """{index: monotonic time since which it has been running (at the latest)}, as
        far as this executor can tell."""
        return {}

    def close(self) -> None:
        pass


class PoolExecutor(Executor):
    """A local process pool (without Dask).

    Args:
        workers: the pool's processes (:func:`process_pool`), ≥ 1.
    """

    def __init__(self, workers: int):
        self.name = f"a local process pool of {workers} worker(s)"
        self._size = workers
        self._pool = process_pool(workers)
        self._futures: dict = {}
        self._seen: dict = {}

    def submit(self, function, text, todo, base):
        """As :meth:`Executor.submit`: one pool task per index.

        Args:
            function, text, todo, base: as for :meth:`Executor.submit`.
        """
        for i in todo:
            self._futures[self._pool.submit(function, text, i, base)] = i

    def poll(self, timeout):
        """As :meth:`Executor.poll`; the exception of a run is its result.

        Args:
            timeout: as for :meth:`Executor.poll` (s).
        """
        from concurrent.futures import FIRST_COMPLETED, wait

        done, _ = wait(list(self._futures), timeout=timeout, return_when=FIRST_COMPLETED)
        out = []
        for future in done:
            i = self._futures.pop(future)
            self._seen.pop(i, None)
            error = future.exception()
            out.append((i, error if error is not None else future.result()))
        return out

    @property
    def pending(self):
        return len(self._futures)

    def workers(self):
        return self._size

    def in_flight(self):
        now = time.monotonic()
        for future, i in self._futures.items():
            if future.running():
                self._seen.setdefault(i, now)
        return dict(self._seen)

    def close(self):
        # Runs still in flight are not waited for: their processes are ended (a full
        # disk or a Ctrl-C must not wait for minutes of simulation).
        processes = list(getattr(self._pool, "_processes", {}).values())
        self._pool.shutdown(wait=False, cancel_futures=True)
        for process in processes:
            if process.is_alive():
                process.terminate()


class DaskExecutor(Executor):
    """A Dask client: of a LocalCluster it owns, or of an existing scheduler.

    Args:
        client: a ``dask.distributed.Client``, closed by :meth:`close`.
        cluster: the ``LocalCluster`` it owns, closed by :meth:`close` too; None for an
            existing scheduler (left running).
        name: what runs the runs, for messages.
    """

    def __init__(self, client, cluster=None, *, name: str):
        from dask.distributed import as_completed

        self.name = name
        self.client, self.cluster = client, cluster
        self._completed = as_completed()
        self._futures: dict = {}
        self._seen: dict = {}
        self._workers, self._workers_at = None, -1e9
        self._processing_at = -1e9
        self._token = uuid.uuid4().hex[:8]

    def submit(self, function, text, todo, base):
        """As :meth:`Executor.submit`: one Dask task per index, its key
        ``run-NNNNN-TOKEN`` (TOKEN: random, this executor's own, so that no two
        executors on one scheduler name a task alike).

        Args:
            function, text, todo, base: as for :meth:`Executor.submit`.
        """
        todo = list(todo)
        keys = [f"run-{i:05d}-{self._token}" for i in todo]
        futures = self.client.map(
            function, [text] * len(todo), todo, [base] * len(todo), key=keys, pure=False
        )
        for future, i in zip(futures, todo, strict=True):
            self._futures[future.key] = i
            self._completed.add(future)

    def poll(self, timeout):
        """As :meth:`Executor.poll`; a task that failed (its worker killed, KilledWorker)
        gives its exception as its result.

        Args:
            timeout: as for :meth:`Executor.poll` (s).
        """
        deadline = time.monotonic() + timeout
        while not self._completed.has_ready() and time.monotonic() < deadline:
            time.sleep(min(0.05, timeout))
        out = []
        for future in (
            self._completed.next_batch(block=False) if self._completed.has_ready() else ()
        ):
            i = self._futures.pop(future.key)
            self._seen.pop(i, None)
            try:
                out.append((i, future.result()))
            except Exception as e:  # noqa: BLE001 - the worker died (KilledWorker...)
                out.append((i, e))
        return out

    @property
    def pending(self):
        return len(self._futures)

    def workers(self):
        now = time.monotonic()
        if now - self._workers_at >= 2.0:
            self._workers_at = now
            try:
                self._workers = len(self.client.scheduler_info(n_workers=-1)["workers"])
            except Exception:  # noqa: BLE001 - a scheduler gone away: unknown for now
                self._workers = None
        return self._workers

    def in_flight(self):
        now = time.monotonic()
        if now - self._processing_at >= 5.0:
            self._processing_at = now
            try:
                processing = self.client.processing()
            except Exception:  # noqa: BLE001 - best effort
                processing = {}
            running = {k for keys in processing.values() for k in keys}
            for key in running:
                if key in self._futures:
                    self._seen.setdefault(self._futures[key], now)
        return dict(self._seen)

    def close(self):
        for thing in (self.client, self.cluster):
            if thing is None:
                continue
            with contextlib.suppress(Exception):  # closing is best effort
                thing.close(timeout=CLOSE_TIMEOUT)


def open_executor(
    *,
    workers: int,
    scheduler: str | None,
    connect_timeout: float,
    notify,
    dashboard: str | None = None,
) -> Executor:
    """The executor of a campaign: a LocalCluster of ``workers`` single-threaded worker
    processes, the scheduler at ``scheduler``, or (no Dask) a process pool.

    Args:
        workers: the processes of the local cluster or pool, ≥ 1 (unused with
            ``scheduler``).
        scheduler: the address of a running Dask scheduler (``tcp://host:8786``), or
            None for a local cluster (:data:`CLUSTER_START_TIMEOUT` s to start).
        connect_timeout: bound (s) on reaching ``scheduler``: the probe
            (:func:`probe_scheduler`), then the Dask handshake (given 5 s more).
        notify: called with a one-line message (that Dask is not installed and a
            process pool runs instead; that it connects to ``scheduler``, and for how
            long at most).
        dashboard: the address of the local cluster's Dask dashboard (``":8787"``);
            None: none (the default: no port to find taken).

    Raises:
        ValueError: the scheduler cannot be reached in ``connect_timeout`` s, or is not a
            Dask scheduler (one line naming the address and what answered).
    """
    try:
        from dask.distributed import Client, LocalCluster
    except ImportError:
        if scheduler is not None:
            raise ValueError("--scheduler needs Dask: pip install 'drake_fdi[campaign]'") from None
        notify(
            "campaign: Dask is not installed (pip install 'drake_fdi[campaign]'); running on "
            "a local process pool"
        )
        return PoolExecutor(workers)
    if scheduler is None:

        def start():
            cluster = LocalCluster(
                n_workers=workers,
                threads_per_worker=1,
                processes=True,
                # None is distributed's default port (8787, "already in use" when another
                # job holds it); ":0" a free port of its own: no dashboard asked, no warning
                dashboard_address=dashboard or ":0",
                # CRITICAL: a worker's heartbeat that meets the closing scheduler at the
                # end logs an ERROR traceback; a run's own failure comes back in its record
                silence_logs=logging.CRITICAL,
            )
            return Client(cluster), cluster

        client, cluster = _bounded(
            start,
            CLUSTER_START_TIMEOUT,
            f"the local Dask cluster of {workers} worker(s) did not start within "
            f"{CLUSTER_START_TIMEOUT:g} s",
        )
        return DaskExecutor(client, cluster, name=f"a local Dask cluster of {workers} worker(s)")
    notify(f"campaign: connecting to {scheduler} (up to {connect_timeout:g} s)")
    probe_scheduler(scheduler, timeout=connect_timeout)

    def connect():
        return Client(scheduler, timeout=connect_timeout)

    client = _bounded(
        connect,
        connect_timeout + 5.0,
        f"--scheduler {scheduler}: the Dask handshake did not complete within "
        f"{connect_timeout:g} s (--connect-timeout)",
        errors=f"--scheduler {scheduler}: cannot connect",
    )
    return DaskExecutor(client, name=f"the Dask scheduler at {scheduler}")


def _bounded(function, timeout: float, late: str, *, errors: str | None = None):
    """``function()`` in a thread, waited for at most ``timeout`` s (ValueError ``late``
    then; with ``errors``, an exception it raises as ValueError ``errors (...)``)."""
    result: dict = {}

    def target():
        try:
            result["value"] = function()
        except BaseException as e:  # noqa: BLE001 - handed to the caller
            result["error"] = e

    thread = threading.Thread(target=target, name="campaign-connect", daemon=True)
    thread.start()
    thread.join(timeout)
    if thread.is_alive():
        raise ValueError(late)
    if "error" in result:
        e = result["error"]
        if errors is not None and isinstance(e, Exception):
            raise ValueError(f"{errors} ({' '.join(str(e).split())})") from None
        raise e
    return result["value"]


def _split_address(address: str):
    """(host, port) of a TCP address ``tcp://host:port`` or ``host:port``, else None."""
    scheme, sep, rest = address.partition("://")
    if not sep:
        scheme, rest = "tcp", address
    if scheme != "tcp":
        return None
    host, _, port = rest.rpartition(":")
    host = host.strip("[]")
    if not host or not port.isdigit():
        raise ValueError(f"--scheduler {address}: expected tcp://HOST:PORT, e.g. tcp://host:8786")
    return host, int(port)


def _looks_like_dask(data: bytes) -> bool:
    """Whether ``data`` opens a Dask message: its total size and its frame count
    (little-endian uint64s), both plausible."""
    if len(data) < 16:
        return False
    total, frames = struct.unpack("<QQ", data[:16])
    return 8 <= total <= 2**30 and 1 <= frames <= 10_000


def probe_scheduler(address: str, *, timeout: float = 30.0) -> None:
    """Checks that a Dask scheduler answers at ``address`` (``tcp://host:port``) within
    ``timeout`` s; ValueError naming the address and what answered otherwise. Other
    schemes (``tls://``, ``ucx://``) are not probed.

    Args:
        address: ``tcp://HOST:PORT`` or ``HOST:PORT`` (another form of a TCP address is
            a ValueError); an address of another scheme returns at once.
        timeout: bound (s) on the connection and on the answer to it.
    """
    target = _split_address(address)
    if target is None:
        return
    deadline = time.monotonic() + timeout
    try:
        sock = socket.create_connection(target, timeout=timeout)
    except ConnectionRefusedError:
        raise ValueError(
            f"--scheduler {address}: nothing listens there (connection refused); start a "
            "scheduler (dask scheduler) or check the address"
        ) from None
    except TimeoutError:
        raise ValueError(
            f"--scheduler {address}: no answer to a TCP connection within {timeout:g} s "
            "(--connect-timeout): a host that is down, or a firewall"
        ) from None
    except OSError as e:
        raise ValueError(f"--scheduler {address}: cannot connect: {e.strerror or e}") from None
    with sock:
        data = _receive(sock, min(GREETING_WAIT, timeout / 2))
        if data is None:  # silent: a Dask scheduler greets at once; is it HTTP?
            with contextlib.suppress(OSError):
                sock.sendall(f"GET / HTTP/1.0\r\nHost: {target[0]}\r\n\r\n".encode())
            data = _receive(sock, max(0.1, deadline - time.monotonic()))
            if data is None:
                raise ValueError(
                    f"--scheduler {address}: something accepted the connection but said "
                    f"nothing in {timeout:g} s: not a Dask scheduler (or a hung one)"
                )
        if _looks_like_dask(data):
            return
        if data.startswith(b"HTTP/"):
            status = data.split(b"\r\n", 1)[0].decode("latin-1")
            raise ValueError(
                f"--scheduler {address}: an HTTP server answered ({status}), not a Dask "
                "scheduler (a dashboard's port? a scheduler listens on 8786 by default)"
            )
        if not data:
            raise ValueError(
                f"--scheduler {address}: something accepted the connection and closed it "
                "without a word: not a Dask scheduler"
            )
        raise ValueError(
            f"--scheduler {address}: something that is not a Dask scheduler answered "
            f"({data[:32]!r})"
        )


def _receive(sock, timeout: float) -> bytes | None:
    """Up to 64 bytes that arrive within ``timeout`` s (b"" if the peer closed; None if
    nothing came)."""
    sock.settimeout(max(timeout, 0.01))
    deadline = time.monotonic() + timeout
    data = b""
    try:
        while len(data) < 16:
            chunk = sock.recv(64)
            if not chunk:
                return data
            data += chunk
            if data.startswith(b"HTTP/") and b"\r\n" in data:
                return data
            sock.settimeout(max(deadline - time.monotonic(), 0.01))
    except TimeoutError:
        return data or None
    except OSError:
        return data
    return data
