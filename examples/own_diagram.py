"""drake_fdi blocks in your own DiagramBuilder: friction, PID, faults and the monitor.

    python examples/own_diagram.py --out out/own_diagram

The same wiring as the README's snippet, as a reusable function plus a thin main().
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
from pydrake.systems.analysis import ApplySimulatorConfig, Simulator
from pydrake.systems.controllers import PidController
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import LogVectorOutput, TrajectorySource

import drake_fdi
from drake_fdi.arm import ARM_INITIAL_POSITION, PAPER_FRICTION, paper_trajectory


def simulate(*, faults=None, duration: float = 6.0, window: float = 1.0, horizon: float = 2.0):
    """Runs the arm with its own diagram; returns a dict of logged arrays.

    Keys: ``time``, ``residual``, ``threshold``, ``detection_time``, ``correlation``,
    ``magnitude``, ``status`` (one row per 1/1024 s sample), ``labels`` (the patterns)
    and ``diagnosis`` (the monitor's verdict, a drake_fdi.Diagnosis).
    """
    if faults is None:
        faults = [drake_fdi.LossOfEfficiency(actuator=1, fraction=0.05, start=3.0)]
    builder = DiagramBuilder()
    plant = drake_fdi.add_two_link_arm(builder)
    friction = PAPER_FRICTION
    joint_friction = builder.AddSystem(drake_fdi.JointFriction(plant, friction))
    pid = builder.AddSystem(PidController(kp=[1e4, 4e3], ki=[1e4, 4e3], kd=[600, 200]))
    target = builder.AddSystem(TrajectorySource(paper_trajectory(), 1))
    injector = builder.AddSystem(drake_fdi.FaultInjector(plant, faults))
    state = plant.get_state_output_port()
    command = pid.get_output_port_control()
    builder.Connect(state, joint_friction.get_input_port())
    builder.Connect(
        joint_friction.get_output_port(), plant.get_applied_generalized_force_input_port()
    )
    builder.Connect(state, pid.get_input_port_estimated_state())
    builder.Connect(target.get_output_port(), pid.get_input_port_desired_state())
    builder.Connect(command, injector.GetInputPort("commanded_actuation"))
    builder.Connect(state, injector.GetInputPort("state"))
    builder.Connect(injector.GetOutputPort("actuation"), plant.get_actuation_input_port())

    residual = builder.AddSystem(drake_fdi.EnergyResidual(plant, friction, window=window))
    threshold = builder.AddSystem(drake_fdi.EnergyThreshold(plant, window=window, floor=0.02))
    detector = builder.AddSystem(drake_fdi.FaultDetector())
    patterns = drake_fdi.FaultPatterns(plant)  # labels from the plant's joints: J1-f1, ...
    isolator = builder.AddSystem(drake_fdi.FaultIsolator(plant, patterns, horizon=horizon))
    builder.Connect(state, residual.GetInputPort("state"))
    builder.Connect(command, residual.GetInputPort("commanded_actuation"))
    builder.Connect(state, threshold.GetInputPort("state"))
    builder.Connect(residual.GetOutputPort("residual"), detector.GetInputPort("residual"))
    builder.Connect(threshold.GetOutputPort("threshold"), detector.GetInputPort("threshold"))
    builder.Connect(state, isolator.GetInputPort("state"))
    builder.Connect(command, isolator.GetInputPort("commanded_actuation"))
    builder.Connect(residual.GetOutputPort("fault_energy"), isolator.GetInputPort("fault_energy"))
    builder.Connect(
        detector.GetOutputPort("detection_time"), isolator.GetInputPort("detection_time")
    )
    ports = {
        "residual": residual.GetOutputPort("residual"),
        "threshold": threshold.GetOutputPort("threshold"),
        "detection_time": detector.GetOutputPort("detection_time"),
        "correlation": isolator.GetOutputPort("correlation"),
        "magnitude": isolator.GetOutputPort("magnitude"),
        "status": isolator.GetOutputPort("status"),
    }
    logs = {name: LogVectorOutput(port, builder, 1 / 1024) for name, port in ports.items()}
    diagram = builder.Build()

    simulator = Simulator(diagram)
    config = drake_fdi.default_simulator_config()
    ApplySimulatorConfig(config, simulator)
    simulator.get_mutable_context().SetAccuracy(config.accuracy)  # for the witness
    context = plant.GetMyMutableContextFromRoot(simulator.get_mutable_context())
    plant.SetPositions(context, ARM_INITIAL_POSITION)
    simulator.AdvanceTo(duration)
    out = {"labels": patterns.labels, "diagnosis": isolator.diagnose(simulator.get_context())}
    for name, log in logs.items():
        found = log.FindLog(simulator.get_context())
        out["time"] = found.sample_times()
        out[name] = found.data().T
    return out


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("out/own_diagram"))
    args = parser.parse_args()
    out = simulate()
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    args.out.mkdir(parents=True, exist_ok=True)
    fig, ax = plt.subplots(figsize=(7, 3.5))
    ax.plot(out["time"], out["residual"][:, 0], label="residual r_E")
    ax.fill_between(out["time"], -out["threshold"][:, 0], out["threshold"][:, 0], alpha=0.3)
    ax.axvline(out["detection_time"][-1, 0], color="tab:red", label="detection")
    ax.set_xlabel("time (s)")
    ax.set_ylabel("energy (J)")
    ax.legend()
    fig.savefig(args.out / "residual.png", dpi=100)
    print(f"{out['diagnosis'].summary()}; wrote {args.out / 'residual.png'}")
    return np.asarray(out["magnitude"][-1])


if __name__ == "__main__":
    main()
