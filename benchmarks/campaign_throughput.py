"""Campaign throughput: runs per minute with 1 and 2 workers, against this machine's own
2-process speedup, and where a campaign run's time goes.

    python benchmarks/campaign_throughput.py [--repeats 2] [--runs 12]
        [--out benchmarks/results/campaign_throughput.json]

Measured, interleaved over ``repeats`` rounds (this machine's speed drifts):
  cpu_loop_1 / cpu_loop_2   one plain CPU-bound Python loop alone, then two copies at once
                            in two spawned processes; machine_speedup = 2 t1 / t2
  campaign_1 / campaign_2   run_campaign of the same ``runs`` runs (the good-encoder example
                            config, 20 s runs) on a Dask LocalCluster of 1 and 2 workers, wall
                            time from the call to the last record written, cluster start-up
                            included; campaign_speedup = rpm_2 / rpm_1
  run_campaign_logging      simulate_scenario of one campaign run (residual logged at 64 Hz)
  run_default_logging       the same scenario with simulate_arm's default logging (every
                            signal at the sensors' 1 kHz)
Also: the per-run overhead outside the simulation (config parse, imports, diagram build,
tracing), the median over all campaign runs, and the cluster's start-up time.
Target (issue 10): scaling = campaign_speedup / machine_speedup >= 0.9.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import tempfile
import time
from dataclasses import replace
from multiprocessing import get_context
from pathlib import Path

from _environment import environment

ROOT = Path(__file__).resolve().parent.parent


def cpu_loop(n: int = 6_000_000) -> float:
    """A plain CPU-bound Python loop; returns its own wall time."""
    start = time.perf_counter()
    total = 0
    for i in range(n):
        total += i * i % 7
    return time.perf_counter() - start


def _loops(copies: int) -> float:
    """Wall time of ``copies`` concurrent loops in spawned processes (start-up excluded:
    the pool is warmed first)."""
    with get_context("spawn").Pool(copies) as pool:
        pool.map(cpu_loop, [10] * copies)  # start the processes
        start = time.perf_counter()
        pool.map(cpu_loop, [6_000_000] * copies)
        return time.perf_counter() - start


def _campaign(text: str, workers: int) -> dict:
    from drake_fdi.campaign import RunRecord, loads_campaign, run_campaign

    with tempfile.TemporaryDirectory() as out:
        metrics = run_campaign(
            loads_campaign(text), out, workers=workers, progress=False, config_text=text
        )
        records = [
            RunRecord.from_json(p.read_text()) for p in sorted(Path(out, "runs").glob("*.json"))
        ]
    failed = [r for r in records if not r.ok]
    if failed:
        raise RuntimeError(f"campaign run failed: {failed[0].error}")
    return {
        "wall_time": metrics["throughput"]["wall_time"],
        "runs_per_minute": metrics["throughput"]["runs_per_minute"],
        "overheads": [r.wall_time - r.simulation_time for r in records],
        "simulation_times": [r.simulation_time for r in records],
    }


def _cluster_startup() -> float:
    from dask.distributed import Client, LocalCluster

    start = time.perf_counter()
    cluster = LocalCluster(
        n_workers=2,
        threads_per_worker=1,
        processes=True,
        dashboard_address=None,
        silence_logs=40,
    )
    client = Client(cluster)
    client.close()
    cluster.close()
    return time.perf_counter() - start


def run(*, repeats: int, runs: int) -> dict:
    from drake_fdi.campaign import EXAMPLE_CONFIG, loads_campaign, run_spec
    from drake_fdi.scenario import simulate_scenario

    text = EXAMPLE_CONFIG.replace("runs: 200 ", f"runs: {runs} ")
    config = loads_campaign(text)
    faulted = next(i for i in range(runs) if run_spec(config, i).faults)
    scenario = run_spec(config, faulted)
    default = replace(scenario, log_period=0.0)
    default._base_directory = ""

    def timed_scenario(s):
        start = time.perf_counter()
        simulate_scenario(s)
        return time.perf_counter() - start

    samples: dict[str, list[float]] = {}
    overheads, simulations = [], []
    startup = []
    for _ in range(repeats):
        samples.setdefault("cpu_loop_1", []).append(_loops(1))
        samples.setdefault("cpu_loop_2", []).append(_loops(2))
        for workers in (1, 2):
            result = _campaign(text, workers)
            samples.setdefault(f"campaign_{workers}", []).append(result["wall_time"])
            samples.setdefault(f"rpm_{workers}", []).append(result["runs_per_minute"])
            overheads += result["overheads"]
            simulations += result["simulation_times"]
        samples.setdefault("run_campaign_logging", []).append(timed_scenario(scenario))
        samples.setdefault("run_default_logging", []).append(timed_scenario(default))
        startup.append(_cluster_startup())
    medians = {k: statistics.median(v) for k, v in samples.items()}
    machine = 2 * medians["cpu_loop_1"] / medians["cpu_loop_2"]
    campaign = medians["rpm_2"] / medians["rpm_1"]
    return {
        "repeats": repeats,
        "runs_per_campaign": runs,
        "run_duration_s": config.base.duration,
        "samples": samples,
        "medians": medians,
        "machine_speedup": machine,
        "campaign_speedup": campaign,
        "scaling": campaign / machine,
        "target_scaling": 0.9,
        "overhead_s_per_run_median": statistics.median(overheads),
        "simulation_s_per_run_median": statistics.median(simulations),
        "cluster_startup_s_median": statistics.median(startup),
        "logging_ratio_default_over_campaign": medians["run_default_logging"]
        / medians["run_campaign_logging"],
        **environment(),
    }


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=2)
    parser.add_argument("--runs", type=int, default=12)
    parser.add_argument(
        "--out", type=Path, default=ROOT / "benchmarks" / "results" / "campaign_throughput.json"
    )
    args = parser.parse_args(argv)
    if args.repeats < 1 or args.runs < 2:
        parser.error("--repeats must be >= 1 and --runs >= 2")
    result = run(repeats=args.repeats, runs=args.runs)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=1) + "\n")
    print(json.dumps({k: v for k, v in result.items() if k != "samples"}, indent=1))


if __name__ == "__main__":
    sys.exit(main())
