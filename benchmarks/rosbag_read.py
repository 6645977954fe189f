"""Speed and memory of reading a ROS 2 bag: a 1-hour, 1 kHz, 7-joint JointState bag.

    python benchmarks/rosbag_read.py [--hours 1] [--repeats 3] [--storage mcap]
        [--out benchmarks/results/rosbag_read.json]

Writes the bag once (``drake_fdi.logs.write_joint_states``: the 7 arm joints of the
Panda, smooth motions, effort in N m, in a temporary folder), then reads it ``repeats``
times with ``drake_fdi.logs.load_log`` for the Panda plant (its two fingers taken at
rest), each read in a fresh process so that its peak resident memory is its own. The
bag is the full length asked (no extrapolation unless ``--hours`` < 1: then the time is
also scaled to one hour, and the JSON says so).

Target (issue 29): one hour read in <= 30 s, in bounded memory (streamed: the peak is the
returned arrays plus a constant, not the bag's size).
"""

from __future__ import annotations

import argparse
import json
import resource
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from _environment import environment

ROOT = Path(__file__).resolve().parent.parent
RATE = 1000.0
JOINTS = [f"panda_joint{i}" for i in range(1, 8)]
FINGERS = ("panda_finger_joint1", "panda_finger_joint2")


def make_bag(path: Path, hours: float, storage: str) -> dict:
    from drake_fdi.logs import write_joint_states

    n = int(round(hours * 3600 * RATE))
    t = np.arange(n) / RATE
    w = np.linspace(0.5, 1.1, 7)
    q = 0.5 * np.sin(w * t[:, None])
    v = 0.5 * w * np.cos(w * t[:, None])
    effort = 5.0 * np.cos(w * t[:, None] + 0.3)
    start = time.perf_counter()
    write_joint_states(
        path, t, JOINTS, q, v, effort, storage=storage, start_ns=1_700_000_000_000_000_000
    )
    wall = time.perf_counter() - start
    size = sum(f.stat().st_size for f in path.rglob("*") if f.is_file())
    return {"messages": n, "write_s": wall, "bag_bytes": size}


def read_once(path: Path) -> dict:
    """One read of the bag in this process: wall time, peak RSS, the arrays' bytes."""
    sys.path.insert(0, str(ROOT / "examples"))
    import panda_real_data

    from drake_fdi.logs import load_log

    plant = panda_real_data.panda_plant()
    before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    start = time.perf_counter()
    t, x, u, info = load_log(path, plant, at_rest=FINGERS)
    wall = time.perf_counter() - start
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    return {
        "read_s": wall,
        "samples": int(info["samples"]),
        "peak_rss_mib": peak / 1024,
        "rss_before_read_mib": before / 1024,
        "returned_arrays_mib": (t.nbytes + x.nbytes + u.nbytes) / 2**20,
    }


def run(*, hours: float, repeats: int, storage: str) -> dict:
    folder = Path(tempfile.mkdtemp(prefix="drake_fdi_rosbag_bench_"))
    try:
        bag = folder / "bag"
        written = make_bag(bag, hours, storage)
        print(f"wrote {written['messages']} messages in {written['write_s']:.3g} s")
        reads = []
        for i in range(repeats):
            out = subprocess.run(
                [sys.executable, __file__, "--read-only", str(bag)],
                capture_output=True,
                text=True,
                check=True,
            )
            reads.append(json.loads(out.stdout.splitlines()[-1]))
            print(f"read {i + 1}/{repeats}: {reads[-1]['read_s']:.3g} s")
    finally:
        shutil.rmtree(folder, ignore_errors=True)
    median = statistics.median(r["read_s"] for r in reads)
    per_hour = median / hours
    peak = max(r["peak_rss_mib"] for r in reads)
    base = min(r["rss_before_read_mib"] for r in reads)
    returned = reads[0]["returned_arrays_mib"]
    return {
        **environment(),
        "storage": storage,
        "hours": hours,
        "rate_hz": RATE,
        "joints": len(JOINTS),
        **written,
        "bag_mib": written["bag_bytes"] / 2**20,
        "repeats": repeats,
        "reads": reads,
        "median_read_s": median,
        "messages_per_s": written["messages"] / median,
        "read_s_per_hour": per_hour,
        "extrapolated_to_one_hour": hours < 1,
        "peak_rss_growth_mib": peak - base,
        "returned_arrays_mib": returned,
        "targets": {"one hour read in <= 30 s": per_hour <= 30.0},
    }


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--hours", type=float, default=1.0)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--storage", default="mcap", choices=("mcap", "sqlite3"))
    parser.add_argument("--read-only", type=Path, default=None, help=argparse.SUPPRESS)
    parser.add_argument(
        "--out", type=Path, default=Path(__file__).parent / "results" / "rosbag_read.json"
    )
    args = parser.parse_args()
    if args.read_only is not None:
        print(json.dumps(read_once(args.read_only)))
        return
    summary = run(hours=args.hours, repeats=args.repeats, storage=args.storage)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(summary, indent=2) + "\n")
    keys = ("median_read_s", "read_s_per_hour", "peak_rss_growth_mib", "returned_arrays_mib")
    print(json.dumps({k: summary[k] for k in (*keys, "targets")}, indent=1))
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
