"""The energy balance of a real robot: one recorded Franka Emika Panda run.

    python examples/panda_real_data.py --data ../shared/data/franka_panda_gaz2019 --out out/panda

Applies drake_fdi's offline energy kernel (the same EnergyBalance the EnergyResidual block
uses) to real joint positions, velocities and torques recorded at ~1 kHz on a Panda
(Gaz et al., RA-L 2019; nominal data, no fault), with the URDF of the PyPI package
``example-robot-data`` (``pip install example-robot-data``, 131 MB) and the friction model
identified in the same paper (drake_fdi.SigmoidFriction). What a fault-free residual
looks like on hardware tells how large the threshold (18)–(19) must be there.
"""

from __future__ import annotations

import argparse
import re
import sys
from pathlib import Path

import numpy as np
from pydrake.multibody.parsing import Parser
from pydrake.multibody.plant import MultibodyPlant

import drake_fdi
from drake_fdi.energy import windowed_residual

#: Friction identified by Gaz et al. 2019 for joints 1..7 (N m, rad/s).
GAZ_FRICTION = dict(
    amplitude=[0.54615, 0.87224, 0.64068, 1.2794, 0.83904, 0.30301, 0.56489],
    offset=[0.039533, 0.025882, -0.04607, 0.036194, 0.026226, -0.021047, 0.0035526],
    steepness=[5.1181, 9.0657, 10.136, 5.5903, 8.3469, 17.133, 10.336],
)
_URDF = "cmeel.prefix/share/example-robot-data/robots/panda_description/urdf/panda.urdf"


def find_panda_urdf() -> Path:
    """panda.urdf of the installed example-robot-data package."""
    for entry in sys.path:
        path = Path(entry) / _URDF
        if path.is_file():
            return path
    raise FileNotFoundError("panda.urdf not found: pip install example-robot-data (or pass --urdf)")


def panda_plant(urdf: Path | None = None) -> MultibodyPlant:
    """A finalized continuous Panda plant: meshes stripped, base welded, 7 joint actuators."""
    text = (urdf or find_panda_urdf()).read_text()
    text = re.sub(r"<(visual|collision)\b.*?</\1>", "", text, flags=re.S)
    text = re.sub(r"<safety_controller\b[^>]*/>", "", text)  # unsupported by Drake
    plant = MultibodyPlant(0.0)
    Parser(plant).AddModelsFromString(text, "urdf")
    plant.WeldFrames(plant.world_frame(), plant.GetFrameByName("panda_link0"))
    if plant.num_actuators() == 0:
        for i in range(1, 8):
            joint = plant.GetJointByName(f"panda_joint{i}")
            plant.AddJointActuator(f"panda_joint{i}_actuator", joint)
    plant.Finalize()
    return plant


def load_run(data: Path):
    """(t, q, v, tau) of the recorded run, one row per sample, joints 1..7."""
    t = np.loadtxt(data / "time.txt")
    q, v, tau = (
        np.loadtxt(data / f"{name}.txt").reshape(-1, 7)
        for name in ("positions", "velocity", "torques")
    )
    return t - t[0], q, v, tau


def panda_log(data: Path, *, urdf: Path | None = None, friction: bool = True):
    """(plant, t, x, tau, friction) of the recorded run: the plant's state [q; v] with the
    fingers at rest, and the friction of Gaz et al. (zero for the fingers)."""
    plant = panda_plant(urdf)
    t, q, v, tau = load_run(data)
    n = plant.num_velocities()
    x = np.zeros((len(t), plant.num_positions() + n))
    for i in range(7):
        joint = plant.GetJointByName(f"panda_joint{i + 1}")
        x[:, joint.position_start()] = q[:, i]
        x[:, plant.num_positions() + joint.velocity_start()] = v[:, i]
    pad = n - 7  # the fingers: no friction model, at rest
    model = drake_fdi.SigmoidFriction(
        amplitude=np.r_[GAZ_FRICTION["amplitude"], np.zeros(pad)] * (1.0 if friction else 0.0),
        offset=np.r_[GAZ_FRICTION["offset"], np.zeros(pad)],
        steepness=np.r_[GAZ_FRICTION["steepness"], np.ones(pad)],
    )
    return plant, t, x, tau, model


def energy_balance(
    data: Path, *, urdf: Path | None = None, window: float = 1.0, friction: bool = True
) -> dict:
    """W(t) (eq. 15) and the windowed residual (16) of the recorded run."""
    plant, t, x, tau, model = panda_log(data, urdf=urdf, friction=friction)
    v = x[:, plant.num_positions() :][:, :7]
    balance = drake_fdi.EnergyBalance(plant, model)
    w = balance.fault_energy(t, x, tau)
    residual = windowed_residual(t, w, window=window)
    power = np.sum(v * tau, axis=1)
    work = np.concatenate([[0.0], np.cumsum(0.5 * (power[1:] + power[:-1]) * np.diff(t))])
    return dict(
        t=t,
        fault_energy=w,
        residual=residual,
        absolute_work=float(np.sum(np.abs(0.5 * (power[1:] + power[:-1])) * np.diff(t))),
        work=work,
    )


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", type=Path, default=Path("../shared/data/franka_panda_gaz2019"))
    parser.add_argument("--urdf", type=Path, default=None)
    parser.add_argument("--out", type=Path, default=Path("out/panda"))
    args = parser.parse_args()
    with_friction = energy_balance(args.data, urdf=args.urdf)
    without = energy_balance(args.data, urdf=args.urdf, friction=False)
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    args.out.mkdir(parents=True, exist_ok=True)
    fig, axes = plt.subplots(2, 1, figsize=(8, 6), sharex=True)
    for result, label in ((with_friction, "friction of Gaz et al."), (without, "no friction")):
        axes[0].plot(result["t"], result["fault_energy"], label=f"W(t), {label}")
        axes[1].plot(result["t"], result["residual"], label=f"r_E (T = 1 s), {label}")
    axes[0].set_ylabel("energy (J)")
    axes[1].set_ylabel("energy (J)")
    axes[1].set_xlabel("time (s)")
    for ax in axes:
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    axes[0].set_title("Fault-free Panda run: the energy balance's model error")
    fig.tight_layout()
    fig.savefig(args.out / "panda_energy.png", dpi=110)
    r = with_friction["residual"]
    print(
        f"work through the joints {with_friction['absolute_work']:.0f} J (absolute); W at the "
        f"end {with_friction['fault_energy'][-1]:+.1f} J with friction, "
        f"{without['fault_energy'][-1]:+.1f} J without; windowed residual std {r.std():.2f} J, "
        f"max |r_E| {np.abs(r).max():.2f} J; wrote {args.out / 'panda_energy.png'}"
    )


if __name__ == "__main__":
    main()
