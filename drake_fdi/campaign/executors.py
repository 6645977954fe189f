"""Where a campaign's runs execute: a Dask LocalCluster, an existing Dask scheduler, or a
local process pool when Dask is not installed."""

import os
import sys
import threading
import time

__all__ = ["execute", "exit_with_parent"]


def execute(function, text, todo, base, *, workers, scheduler):
    """Yields the records of the runs ``todo``, as they complete."""
    if not todo:
        return
    try:
        from dask.distributed import Client, LocalCluster, as_completed
    except ImportError:
        if scheduler is not None:
            raise ValueError("--scheduler needs Dask: pip install 'drake_fdi[campaign]'") from None
        print(
            "campaign: Dask is not installed (pip install 'drake_fdi[campaign]'); running on "
            "a local process pool",
            file=sys.stderr,
        )
        yield from execute_pool(function, text, todo, base, workers=workers)
        return
    cluster = None
    if scheduler is None:
        cluster = LocalCluster(
            n_workers=workers,
            threads_per_worker=1,
            processes=True,
            dashboard_address=None,
            silence_logs=40,
        )
        client = Client(cluster)
    else:
        try:
            client = Client(scheduler, timeout=10)
        except (OSError, TimeoutError) as e:
            raise ValueError(f"--scheduler {scheduler!r}: cannot connect ({e})") from None
    try:
        futures = client.map(function, [text] * len(todo), todo, [base] * len(todo), pure=False)
        for future in as_completed(futures):
            yield future.result()
    finally:
        client.close()
        if cluster is not None:
            cluster.close()


def execute_pool(function, text, todo, base, *, workers):
    from concurrent.futures import ProcessPoolExecutor, as_completed
    from multiprocessing import get_context

    with ProcessPoolExecutor(
        max_workers=workers,
        mp_context=get_context("spawn"),
        initializer=exit_with_parent,
        initargs=(os.getpid(),),
    ) as pool:
        futures = [pool.submit(function, text, i, base) for i in todo]
        for future in as_completed(futures):
            yield future.result()


def exit_with_parent(parent: int, period: float = 0.25) -> None:
    """Worker initializer: the worker ends itself as soon as its parent process is gone
    (a SIGKILLed campaign or ``drake-fdi paper`` must not leave workers simulating on)."""

    def watch():
        while True:
            if os.getppid() != parent:
                os._exit(1)
            time.sleep(period)

    threading.Thread(target=watch, name="exit-with-parent", daemon=True).start()
