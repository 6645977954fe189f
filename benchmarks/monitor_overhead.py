"""What the monitor costs beside the robot it watches: the paper's arm, the UR5 and the
Panda, interleaved repeats, ratios to the baseline of the same robot.

    python benchmarks/monitor_overhead.py [--repeats 5] [--duration 10]
        [--out benchmarks/results/monitor_overhead.json]

Part 1, the paper's scenario (arm, PID, 1/1024 s logging of the plant's signals, RK3 at
1e-5 with steps <= 1/1024 s, no fault), each run through ``ExperimentDiagram.simulate``:
  baseline            arm + friction + PID + fault injector (no monitor)
  sampled             the default monitor (sampled, supplied energy integrated by the
                      simulator, decisions every 1/16 s), its signals not logged
  sampled_logged      the same with every monitor signal in the result (simulate_arm's
                      default)
  sampled_observer    the default monitor and the momentum observer
  sampled_on_samples  supplied_energy="samples" (the trapezoid of the samples: nothing of
                      the monitor in derivative evaluations)
  block               the SampledMonitor block in the diagram (a C++ ring of samples, one
                      Python event per batch), as add_energy_monitor wires it
  continuous_witness  the continuous chain of 0.2.0 (witness-located detection)
  continuous_sampled  the continuous chain with the sampled detector
Part 2, scaling: one harness per robot (InverseDynamicsController tracking sinusoids,
state logged at 1/1024 s), baseline vs the default monitor, cost per simulated second.
Part 3, the streaming kernel alone on each robot's logged samples: amortized cost per
sample at batches of 16 and of 1024 samples.

CPU time of this process (``time.process_time``) is reported beside wall time: other
work on the shared machine moves wall time more than CPU time. Writes JSON.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from pathlib import Path

import numpy as np
from _environment import environment

import drake_fdi
from drake_fdi import DetectorConfig, MonitorConfig

ROOT = Path(__file__).resolve().parent.parent

ARM = {
    "baseline": dict(monitor=False),
    "sampled": dict(log_monitor=False),
    "sampled_logged": dict(log_monitor=True),
    "sampled_observer": dict(log_monitor=False, monitor_config=MonitorConfig(observe=True)),
    "sampled_on_samples": dict(
        log_monitor=False, monitor_config=MonitorConfig(supplied_energy="samples")
    ),
    "block": dict(log_monitor=False, monitor_block=True),
    "continuous_witness": dict(
        log_monitor=False, monitor_config=MonitorConfig(implementation="continuous")
    ),
    "continuous_sampled": dict(
        log_monitor=False,
        monitor_config=MonitorConfig(
            implementation="continuous", detector=DetectorConfig(localization="sampled")
        ),
    ),
}


def timed(handles, duration: float) -> tuple[float, float]:
    """(wall s, CPU s) of ``handles.simulate(duration)`` (building excluded)."""
    wall, cpu = time.perf_counter(), time.process_time()
    handles.simulate(duration)
    return time.perf_counter() - wall, time.process_time() - cpu


def robots():
    """{name: builder(monitor: bool) -> ExperimentDiagram} of the scaling harness."""
    sys.path.insert(0, str(ROOT / "tests"))
    sys.path.insert(0, str(ROOT / "examples"))
    import panda_real_data
    from pydrake.systems.framework import DiagramBuilder
    from pydrake.trajectories import PiecewisePolynomial

    from drake_fdi.experiment import InverseDynamicsGains, build_tracking_diagram
    from drake_fdi.logs import plant_from_urdf
    from robots import UR5_URDF, find_robot_file

    def sinusoids(plant, duration=12.0):
        n = plant.num_positions()
        t = np.linspace(0.0, duration, 481)
        home = np.zeros(n)
        lower, upper = plant.GetPositionLowerLimits(), plant.GetPositionUpperLimits()
        finite = np.isfinite(lower) & np.isfinite(upper)
        home[finite] = 0.5 * (lower[finite] + upper[finite])
        span = np.where(finite, 0.25 * (upper - lower), 0.6)
        amplitude = np.minimum(span, 0.6)
        frequency = 0.11 + 0.07 * np.arange(n)
        q = home[:, None] + amplitude[:, None] * np.sin(2 * np.pi * frequency[:, None] * t)
        return PiecewisePolynomial.CubicShapePreserving(t, q, zero_end_point_derivatives=True)

    def harness(make_plant):
        def build(monitor: bool):
            builder = DiagramBuilder()
            plant = make_plant(builder)
            return build_tracking_diagram(
                builder,
                plant,
                trajectory=sinusoids(plant),
                gains=InverseDynamicsGains(),
                friction=drake_fdi.CoulombViscousFriction(0.5, 0.2),
                monitor=monitor,
                log_monitor=False,
            )

        return build

    def urdf_plant(path):
        def make(builder):
            plant = plant_from_urdf(path)
            return builder.AddSystem(plant)

        return make

    return {
        "arm": harness(lambda b: drake_fdi.add_two_link_arm(b, scene_graph=False)),
        "ur5": harness(urdf_plant(find_robot_file(UR5_URDF))),
        "panda": harness(urdf_plant(panda_real_data.find_panda_urdf())),
    }


def kernel_cost(build, duration: float) -> dict:
    """The kernel alone on one run's logged samples: µs per sample at two batch sizes."""
    from drake_fdi.kernel import MonitorKernel

    handles = build(False)
    result = handles.simulate(duration)
    t = result.time
    x = np.hstack([result["q"], result["v"]])
    u = result["commanded_actuation"]
    kernel = MonitorKernel(
        handles.plant, drake_fdi.CoulombViscousFriction(0.5, 0.2), config=MonitorConfig()
    )
    out = {}
    for size in (16, 1024):
        state = kernel.initial_state()
        cpu = time.process_time()
        for i in range(0, len(t), size):
            kernel.update(state, t[i : i + size], x[i : i + size], u[i : i + size])
        out[f"batch_{size}_us_per_sample"] = 1e6 * (time.process_time() - cpu) / len(t)
    out["dof"] = handles.plant.num_velocities()
    return out


def run(*, repeats: int, duration: float) -> dict:
    samples = {name: {"wall": [], "cpu": []} for name in ARM}
    scaling = {}
    builders = robots()
    for name in builders:
        scaling[name] = {"baseline": {"wall": [], "cpu": []}, "monitored": {"wall": [], "cpu": []}}
    for i in range(repeats):
        for name, options in ARM.items():
            wall, cpu = timed(drake_fdi.build_arm_diagram(**options), duration)
            samples[name]["wall"].append(wall)
            samples[name]["cpu"].append(cpu)
        for name, build in builders.items():
            for variant, monitor in (("baseline", False), ("monitored", True)):
                wall, cpu = timed(build(monitor), duration)
                scaling[name][variant]["wall"].append(wall)
                scaling[name][variant]["cpu"].append(cpu)
        print(f"repeat {i + 1}/{repeats} done", file=sys.stderr)

    def medians(d):
        return {k: statistics.median(v) for k, v in d.items()}

    arm = {name: medians(v) for name, v in samples.items()}
    base = arm["baseline"]
    for m in arm.values():
        m["ratio_cpu"] = m["cpu"] / base["cpu"]
        m["ratio_wall"] = m["wall"] / base["wall"]
        m["monitor_ms_per_simulated_s_cpu"] = 1e3 * (m["cpu"] - base["cpu"]) / duration
    scale = {}
    for name, variants in scaling.items():
        b, m = medians(variants["baseline"]), medians(variants["monitored"])
        scale[name] = {
            "baseline_s_per_simulated_s_cpu": b["cpu"] / duration,
            "monitor_s_per_simulated_s_cpu": (m["cpu"] - b["cpu"]) / duration,
            "ratio_cpu": m["cpu"] / b["cpu"],
            "ratio_wall": m["wall"] / b["wall"],
            "samples": variants,
        }
    kernels = {name: kernel_cost(build, duration) for name, build in builders.items()}
    return {
        "scenario": f"paper arm, {duration:g} s, no fault, log period 1/1024 s, RK3 at 1e-5",
        **environment(),
        "repeats": repeats,
        "arm": arm,
        "arm_samples": samples,
        "scaling": scale,
        "kernel": kernels,
    }


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--duration", type=float, default=10.0)
    parser.add_argument(
        "--out", type=Path, default=Path(__file__).parent / "results" / "monitor_overhead.json"
    )
    args = parser.parse_args()
    summary = run(repeats=args.repeats, duration=args.duration)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    temporary = args.out.with_suffix(".json.tmp")
    temporary.write_text(json.dumps(summary, indent=2) + "\n")
    temporary.replace(args.out)
    for name, m in summary["arm"].items():
        print(f"arm {name:20s} x{m['ratio_cpu']:.2f} CPU (x{m['ratio_wall']:.2f} wall)")
    for name, m in summary["scaling"].items():
        print(
            f"{name:6s} monitor {1e3 * m['monitor_s_per_simulated_s_cpu']:.1f} ms per "
            f"simulated s, x{m['ratio_cpu']:.2f} CPU"
        )
    for name, m in summary["kernel"].items():
        print(
            f"{name:6s} kernel {m['batch_16_us_per_sample']:.1f} µs/sample (batches of 16), "
            f"{m['batch_1024_us_per_sample']:.1f} (1024)"
        )
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
