"""Logs of the paper's arm without a simulation: a smooth motion and the actuation that
drives it, from Drake's inverse dynamics (the energy balance holds to ~1e-5 J on 1 s
windows at 1 kHz). For the tests of log files, calibration and the commands."""

import numpy as np
from pydrake.multibody.tree import MultibodyForces

from drake_fdi.arm import PAPER_FRICTION, two_link_arm_urdf
from drake_fdi.logs import plant_from_urdf

ARM_HEADER = "time,q:J1,q:J2,v:J1,v:J2,u:J1,u:J2"


def arm_plant_from_urdf():
    """The arm as ``drake-fdi identify/analyze`` build it."""
    return plant_from_urdf(two_link_arm_urdf())


def arm_log(plant=None, *, duration=4.0, rate=1000.0, amplitude=(0.8, 0.6)):
    """(t, x, u) of the arm tracking q = q0 + a sin(ω t) (a = 0: at rest, held)."""
    plant = plant or arm_plant_from_urdf()
    context = plant.CreateDefaultContext()
    t = np.arange(0.0, duration, 1.0 / rate)
    w, a = np.array([1.3, 2.1]), np.asarray(amplitude, dtype=float)
    q = a * np.sin(w * t[:, None]) + np.array([-1.0, 0.3])
    v = a * w * np.cos(w * t[:, None])
    vd = -a * w * w * np.sin(w * t[:, None])
    friction = PAPER_FRICTION.for_plant(plant)
    u = np.empty((len(t), plant.num_actuators()))
    for k in range(len(t)):
        plant.SetPositions(context, q[k])
        plant.SetVelocities(context, v[k])
        tau = plant.CalcInverseDynamics(context, vd[k], MultibodyForces(plant))
        u[k] = tau - plant.CalcGravityGeneralizedForces(context) + friction.torque(v[k])
    return t, np.hstack([q, v]), u


def write_csv(path, t, x, u, *, header=ARM_HEADER):
    """The arm's log as a CSV file (columns in ARM_HEADER's order)."""
    rows = np.column_stack([t, x, u])
    np.savetxt(path, rows, delimiter=",", header=header, comments="", fmt="%.17g")
    return path


def write_npz(path, t, x, u, **extra):
    """The arm's log as ``drake-fdi simulate`` writes it (no metadata)."""
    np.savez(path, time=t, q=x[:, :2], v=x[:, 2:], commanded_actuation=u, **extra)
    return path
