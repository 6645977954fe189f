"""Wall time of the paper's 20 s scenario with and without the monitor chain.

    python benchmarks/monitor_overhead.py [--repeats 7] [--out benchmarks/results/...json]

Runs, interleaved so that drift of the shared machine hits all variants alike:
  baseline   arm + friction + PID + fault injector, plant/injector signals logged
  monitored  the same plus the monitor chain, identical logging (its outputs are
             evaluated by the detector only)
  monitored_logged  the same with every monitor signal logged too (simulate_arm's default)
Each at 1/1024 s logging, RK3 accuracy 1e-6, no faults. Reports the median of each and
the ratio monitored / baseline, and writes them to JSON.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import time
from pathlib import Path

import drake_fdi

VARIANTS = {
    "baseline": dict(monitor=False),
    "monitored": dict(monitor=True, log_monitor=False),
    "monitored_logged": dict(monitor=True, log_monitor=True),
}


def time_variant(options: dict, duration: float) -> float:
    """Seconds spent in the simulator for one run (building excluded)."""
    handles = drake_fdi.build_arm_diagram(**options)
    simulator = handles.create_simulator()
    context = simulator.get_mutable_context()
    handles.plant.SetPositions(
        handles.plant.GetMyMutableContextFromRoot(context), drake_fdi.ARM_INITIAL_POSITION
    )
    simulator.Initialize()
    start = time.perf_counter()
    simulator.AdvanceTo(duration)
    return time.perf_counter() - start


def run(*, repeats: int = 7, duration: float = 20.0) -> dict:
    """Times every variant ``repeats`` times; returns the summary dict."""
    times: dict[str, list[float]] = {name: [] for name in VARIANTS}
    for i in range(repeats):
        for name, options in VARIANTS.items():
            times[name].append(time_variant(options, duration))
        print(
            f"repeat {i + 1}/{repeats}: "
            + ", ".join(f"{k} {v[-1]:.3f} s" for k, v in times.items())
        )
    median = {name: statistics.median(v) for name, v in times.items()}
    import pydrake

    return {
        "scenario": f"paper arm, {duration:g} s, no fault, log period 1/1024 s, RK3 accuracy 1e-6",
        "machine": f"{platform.machine()}, {os.cpu_count()} cores (shared), "
        f"Python {platform.python_version()}",
        "drake": getattr(pydrake, "__version__", "unknown"),
        "date": time.strftime("%Y-%m-%d %H:%M:%S"),
        "repeats": repeats,
        "times_s": times,
        "median_s": median,
        "realtime_factor_monitored": duration / median["monitored"],
        "ratio_monitored": median["monitored"] / median["baseline"],
        "ratio_monitored_logged": median["monitored_logged"] / median["baseline"],
    }


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=7)
    parser.add_argument("--duration", type=float, default=20.0)
    parser.add_argument(
        "--out", type=Path, default=Path(__file__).parent / "results" / "monitor_overhead.json"
    )
    args = parser.parse_args()
    summary = run(repeats=args.repeats, duration=args.duration)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(summary, indent=2) + "\n")
    m = summary["median_s"]
    print(
        f"median: baseline {m['baseline']:.3f} s, monitored {m['monitored']:.3f} s "
        f"(ratio {summary['ratio_monitored']:.2f}), monitored+logged "
        f"{m['monitored_logged']:.3f} s (ratio {summary['ratio_monitored_logged']:.2f}); "
        f"wrote {args.out}"
    )


if __name__ == "__main__":
    main()
