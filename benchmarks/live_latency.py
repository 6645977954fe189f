"""Speed of the live monitor on the 7-dof Panda at 1 kHz (issue 19).

    python benchmarks/live_latency.py [--repeats 3] [--out benchmarks/results/live_latency.json]

A virtual robot in the same thread publishes the shared Panda run (~1 kHz, Gaz et al.
2019) on ``memq://`` at its own timing, or k times faster; between two messages the
monitor polls (``LiveMonitor.poll(lcm, 0)``: receive, decode, kernel, publish the
verdict at 50 Hz). Measured, interleaved over ``repeats`` rounds (this machine's speed
drifts):

  latency_<k>x     per sample: receipt → verdict (the LCM handler's call → the end of
                   the kernel update that took it), median and p99 (µs); and due →
                   verdict (from the instant the robot should have published it: the
                   thread's lateness included); the mean batch; the lag at the end
  keeps_up_hz      the largest message rate whose due → verdict p99 stays under 20 ms
                   with no lag building up at the end
  kernel_<b>       the kernel alone on the whole run in batches of b samples: µs per
                   sample, and × real time at 1 kHz
  decode_<b>       decoding b messages at once (StatusCodec), µs per message; and
                   lcm's generated decode of one message (decode_lcm)
Targets: p99 receipt → verdict ≤ 1 ms at 1 kHz; keeps up with ≥ 10 kHz; the kernel's
amortized cost per 1 kHz sample ≤ 50 µs (≥ 20× real time). The machine's load (other
processes on its 2 cores) is recorded beside the numbers.
"""

from __future__ import annotations

import argparse
import gc
import json
import os
import statistics
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "examples"))
sys.path.insert(0, str(Path(__file__).resolve().parent))
from _environment import environment  # noqa: E402

DATA = Path(
    os.environ.get("DRAKE_FDI_PANDA_DATA", ROOT.parent / "shared" / "data" / "franka_panda_gaz2019")
)
SPEEDUPS = (1, 2, 5, 10, 20, 40)
#: A rate is kept up with when due → verdict stays under this (p99) and the lag at the
#: end is under it too.
KEEP_UP_P99 = 0.020


def setup():
    import panda_real_data

    from drake_fdi.lcm_messages import StatusCodec
    from drake_fdi.model import EnergyModel
    from drake_fdi.player import read_recording, utimes

    plant, t, x, tau, friction = panda_real_data.panda_log(DATA)
    model = EnergyModel.of_plant(plant, friction)
    recording = read_recording(DATA)
    stamps = utimes(recording)
    messages = StatusCodec("panda", 7).encode(
        stamps, recording.position, recording.velocity, recording.commanded
    )
    return plant, model, (t, x, tau), stamps, messages


def stream(plant, model, stamps, messages, speedup: int, count: int) -> dict:
    """The virtual robot publishing ``count`` messages at ``speedup`` × their timing."""
    from pydrake.lcm import DrakeLcm

    from drake_fdi.live import LiveMonitor, StreamConfig

    lcm = DrakeLcm("memq://")
    monitor = LiveMonitor(  # commissioned: the robot's period given (no start-up hold)
        plant,
        model,
        threshold=5.0,
        publish="FDI_STATUS",
        stream=StreamConfig(sample_period=0.001),
        record_latency=True,
    )
    gc.collect()
    gc.freeze()  # as drake-fdi monitor does: long-lived objects out of the collector's way
    monitor.subscribe(lcm)
    lcm.Subscribe("FDI_STATUS", lambda _: None)
    offsets = (stamps[:count] - stamps[0]) * 1e-6 / speedup  # s after the first
    start = time.perf_counter_ns() + 10_000_000
    due = start + np.round(offsets * 1e9).astype(np.int64)  # ns
    publish = lcm.Publish
    cpu = time.process_time()
    k = 0
    while k < count:
        now = time.perf_counter_ns()
        if due[k] > now:
            wait = (due[k] - now) * 1e-9
            if wait > 3e-4:
                time.sleep(wait - 2e-4)
            while time.perf_counter_ns() < due[k]:
                pass
            now = time.perf_counter_ns()
        while k < count and due[k] <= now:  # what is due (more than one when late)
            publish("PANDA_STATUS", messages[k])
            k += 1
        monitor.poll(lcm, 0.0)
    while monitor.poll(lcm, 0.0):
        pass
    cpu = time.process_time() - cpu
    receipt, done = monitor.receipts_and_verdicts()
    monitor.close()
    wall = (done[-1] - due[0]) * 1e-9
    of_receipt = (done - receipt) * 1e-3
    of_due = (done - due[: len(done)]) * 1e-3
    return {
        "rate_hz": count / (offsets[-1] - offsets[0]),
        "receipt_median_us": float(np.median(of_receipt)),
        "receipt_p99_us": float(np.percentile(of_receipt, 99)),
        "due_median_us": float(np.median(of_due)),
        "due_p99_us": float(np.percentile(of_due, 99)),
        "lag_end_ms": float(of_due[-1] * 1e-3),
        "mean_batch": monitor.stats.samples / max(monitor.stats.batches, 1),
        "cpu_fraction": cpu / wall,
        "samples": int(len(done)),
    }


def kernel_cost(plant, model, log, batch: int) -> float:
    """µs per sample of MonitorKernel.update on the whole run in batches of ``batch``."""
    from drake_fdi.offline import monitor_of_log

    t, x, u = log
    kernel = monitor_of_log(plant, model=model, threshold=5.0)
    state = kernel.initial_state()
    kernel.update(state, t[:batch], x[:batch], u[:batch])  # lazy caches
    state = kernel.initial_state()
    start = time.perf_counter()
    for k in range(0, len(t), batch):
        kernel.update(state, t[k : k + batch], x[k : k + batch], u[k : k + batch])
    return (time.perf_counter() - start) / len(t) * 1e6


def decode_cost(messages, batch: int) -> float:
    from drake_fdi.lcm_messages import StatusCodec

    codec = StatusCodec("panda", 7)
    n = 8192
    start = time.perf_counter()
    for k in range(0, n, batch):
        codec.arrays(codec.decode(messages[k : k + batch]), "commanded")
    return (time.perf_counter() - start) / n * 1e6


def decode_lcm(messages) -> float:
    from drake import lcmt_panda_status

    n = 4096
    start = time.perf_counter()
    for data in messages[:n]:
        lcmt_panda_status.decode(data)
    return (time.perf_counter() - start) / n * 1e6


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--seconds", type=float, default=4.0, help="of stream per rate")
    parser.add_argument("--out", type=Path, default=ROOT / "benchmarks/results/live_latency.json")
    args = parser.parse_args()
    if not (DATA / "time.txt").is_file():
        sys.exit(f"no Panda data at {DATA} (set DRAKE_FDI_PANDA_DATA)")
    plant, model, log, stamps, messages = setup()
    samples: dict[str, list] = {}
    load = [os.getloadavg()]
    for repeat in range(args.repeats):
        for speedup in SPEEDUPS:
            count = min(len(messages), int(args.seconds * 1000 * speedup))
            result = stream(plant, model, stamps, messages, speedup, count)
            for key, value in result.items():
                samples.setdefault(f"latency_{speedup}x_{key}", []).append(value)
        for batch in (1, 16, 64, 256):
            samples.setdefault(f"kernel_{batch}_us", []).append(
                kernel_cost(plant, model, log, batch)
            )
        for batch in (1, 16, 64):
            samples.setdefault(f"decode_{batch}_us", []).append(decode_cost(messages, batch))
        samples.setdefault("decode_lcm_us", []).append(decode_lcm(messages))
        load.append(os.getloadavg())
        print(f"round {repeat + 1}/{args.repeats} done (load {load[-1][0]:.2f})", flush=True)
    medians = {key: statistics.median(values) for key, values in samples.items()}
    kept = [
        medians[f"latency_{s}x_rate_hz"]
        for s in SPEEDUPS
        if medians[f"latency_{s}x_due_p99_us"] <= KEEP_UP_P99 * 1e6
        and medians[f"latency_{s}x_lag_end_ms"] <= KEEP_UP_P99 * 1e3
    ]
    summary = {
        "p99_receipt_to_verdict_1khz_us": medians["latency_1x_receipt_p99_us"],
        "median_receipt_to_verdict_1khz_us": medians["latency_1x_receipt_median_us"],
        "p99_due_to_verdict_1khz_us": medians["latency_1x_due_p99_us"],
        "keeps_up_hz": max(kept) if kept else 0.0,
        "kernel_amortized_us_per_sample": medians["kernel_64_us"],
        "kernel_x_real_time_1khz": 1000.0 / medians["kernel_64_us"],
    }
    out = {
        "repeats": args.repeats,
        "seconds_per_rate": args.seconds,
        "samples": samples,
        "medians": medians,
        "summary": summary,
        "targets": {
            "p99_receipt_to_verdict_1khz_us": 1000.0,
            "keeps_up_hz": 10000.0,
            "kernel_amortized_us_per_sample": 50.0,
        },
        "load_average_1_5_15": load,
        **environment(),
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    temporary = args.out.with_suffix(".json.tmp")
    temporary.write_text(json.dumps(out, indent=1) + "\n")
    temporary.replace(args.out)
    for key, value in summary.items():
        print(f"{key}: {value:.4g}")


if __name__ == "__main__":
    main()
