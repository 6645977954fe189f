"""Wall time of the paper's 20 s scenario with and without the monitor chain.

    python benchmarks/monitor_overhead.py [--repeats 7] [--out benchmarks/results/...json]

Runs, interleaved so that drift of the shared machine hits all variants alike:
  baseline           arm + friction + PID + fault injector, plant/injector signals logged
  monitored          the same plus the whole monitor chain (residual, threshold,
                     detector with witness localization, isolator), identical logging
  monitored_sampled  the same with the detector's sampled localization (1/128 s)
  monitored_logged   monitored, with every monitor signal logged too (simulate_arm's
                     default)
  observed           monitored plus the momentum observer and its diagnoser (1/256 s)
  observer_only      baseline plus the momentum observer and diagnoser alone (no energy
                     chain's isolator; the residual, threshold and detector still run)
Each at 1/1024 s logging, the default simulator (RK3, accuracy 1e-5, steps <= 1/1024 s),
no faults. Reports the median of each and the ratios to the baseline, writes JSON.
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
from drake_fdi import DetectorConfig, MonitorConfig

VARIANTS = {
    "baseline": dict(monitor=False),
    "monitored": dict(monitor=True, log_monitor=False),
    "monitored_sampled": dict(
        monitor=True,
        log_monitor=False,
        monitor_config=MonitorConfig(detector=DetectorConfig(localization="sampled")),
    ),
    "monitored_logged": dict(monitor=True, log_monitor=True),
    "observed": dict(monitor=True, log_monitor=False, monitor_config=MonitorConfig(observe=True)),
    "observer_only": dict(
        monitor=True,
        log_monitor=False,
        monitor_config=MonitorConfig(
            observe=True, isolate=False, detector=DetectorConfig(localization="sampled")
        ),
    ),
}


def time_variant(options: dict, duration: float) -> float:
    """Seconds spent in the simulator for one run (building excluded)."""
    handles = drake_fdi.build_arm_diagram(**options)
    simulator = handles.create_simulator()  # the arm at its initial position, at rest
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
        "scenario": f"paper arm, {duration:g} s, no fault, log period 1/1024 s, RK3 accuracy 1e-5",
        "machine": f"{platform.machine()}, {os.cpu_count()} cores (shared), "
        f"Python {platform.python_version()}",
        "drake": getattr(pydrake, "__version__", "unknown"),
        "date": time.strftime("%Y-%m-%d %H:%M:%S"),
        "repeats": repeats,
        "times_s": times,
        "median_s": median,
        "realtime_factor_monitored": duration / median["monitored"],
        "ratio": {name: median[name] / median["baseline"] for name in VARIANTS},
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
    m, ratio = summary["median_s"], summary["ratio"]
    print("median: " + ", ".join(f"{k} {m[k]:.3f} s (x{ratio[k]:.2f})" for k in m))
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
