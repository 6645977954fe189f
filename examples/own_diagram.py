"""drake_fdi blocks in your own DiagramBuilder: friction, PID and fault injection.

python examples/own_diagram.py --out out/own_diagram
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
from pydrake.systems.analysis import Simulator
from pydrake.systems.controllers import PidController
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource, LogVectorOutput

import drake_fdi


def simulate(*, duration: float = 5.0, faults=None):
    """Holds the arm at q = (0, 0.5) under PID while faults act; returns (t, f, q)."""
    if faults is None:
        faults = [
            drake_fdi.LossOfEfficiency(joint=1, fraction=0.05, start=2.0),
            drake_fdi.Vibration(joint=0, amplitude=2.0, frequency=5.0, start=3.0, end=4.0),
        ]
    builder = DiagramBuilder()
    plant = drake_fdi.add_two_link_arm(builder)
    friction = builder.AddSystem(drake_fdi.JointFriction(plant, drake_fdi.PAPER_FRICTION))
    pid = builder.AddSystem(PidController(kp=[1e4, 4e3], ki=[1e4, 4e3], kd=[600, 200]))
    target = builder.AddSystem(ConstantVectorSource([0.0, 0.5, 0.0, 0.0]))
    injector = builder.AddSystem(drake_fdi.FaultInjector(plant, faults))
    state = plant.get_state_output_port()
    builder.Connect(state, friction.get_input_port())
    builder.Connect(friction.get_output_port(), plant.get_applied_generalized_force_input_port())
    builder.Connect(state, pid.get_input_port_estimated_state())
    builder.Connect(target.get_output_port(), pid.get_input_port_desired_state())
    builder.Connect(pid.get_output_port_control(), injector.GetInputPort("commanded_torque"))
    builder.Connect(state, injector.GetInputPort("state"))
    builder.Connect(injector.GetOutputPort("torque"), plant.get_actuation_input_port())
    f_log = LogVectorOutput(injector.GetOutputPort("fault_torque"), builder, 1 / 1024)
    x_log = LogVectorOutput(state, builder, 1 / 1024)
    diagram = builder.Build()

    simulator = Simulator(diagram)
    context = plant.GetMyMutableContextFromRoot(simulator.get_mutable_context())
    plant.SetPositions(context, [-np.pi / 2, 0.0])
    simulator.AdvanceTo(duration)
    f = f_log.FindLog(simulator.get_context())
    x = x_log.FindLog(simulator.get_context())
    return f.sample_times(), f.data().T, x.data().T[:, :2]


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("out/own_diagram"))
    args = parser.parse_args()
    t, f, q = simulate()
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    args.out.mkdir(parents=True, exist_ok=True)
    fig, axes = plt.subplots(2, 1, sharex=True, figsize=(7, 5))
    axes[0].plot(t, q)
    axes[0].set_ylabel("q (rad)")
    axes[1].plot(t, f)
    axes[1].set_ylabel("fault torque (N m)")
    axes[1].set_xlabel("time (s)")
    fig.savefig(args.out / "fault_torque.png", dpi=100)
    print(f"max |f| = {np.abs(f).max(axis=0)}; wrote {args.out / 'fault_torque.png'}")


if __name__ == "__main__":
    main()
