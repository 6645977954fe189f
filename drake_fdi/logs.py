"""Recorded logs and robot models from files, for offline analysis and the command line.

Log formats (:func:`load_log`):

- ``.npz`` as ``drake-fdi simulate`` writes it: arrays ``time`` (N,), ``q`` (N, nq),
  ``v`` (N, nv) and ``commanded_actuation`` (N, nu) in the plant's order.
- ``.csv`` with a header row naming the columns: ``time``, then ``q:<joint>`` and
  ``v:<joint>`` for the joints' positions and velocities and ``u:<joint>`` for the
  actuation of the actuator that drives ``<joint>`` (the plant's own names), e.g.::

      time,q:J1,q:J2,v:J1,v:J2,u:J1,u:J2
      0.000,-1.5708,0.0,0.0,0.0,0.0,0.0

  Joints of the plant that the file leaves out are taken at rest at 0 (a gripper's
  fingers, say) and say so in the result; an unknown name is an error.
"""

from __future__ import annotations

import csv
import re
from pathlib import Path

import numpy as np

__all__ = ["load_log", "plant_from_urdf"]


def plant_from_urdf(path, *, base: str | None = None):
    """A finalized, continuous MultibodyPlant of a URDF for the monitor.

    Visual and collision geometry is dropped (the monitor needs inertias only). The
    ``base`` link (default: the URDF's root link when nothing welds it) is welded to the
    world; if the URDF declares no actuators (no ``<transmission>``), one is added per
    revolute or prismatic joint, in joint order.
    """
    from pydrake.multibody.parsing import Parser
    from pydrake.multibody.plant import MultibodyPlant

    path = Path(path)
    try:
        text = path.read_text()
    except OSError as e:
        raise ValueError(f"cannot read the URDF {str(path)!r}: {e.strerror or e}") from None
    text = re.sub(r"<(visual|collision)\b.*?</\1>", "", text, flags=re.S)
    text = re.sub(r"<safety_controller\b[^>]*/>", "", text)  # not supported by Drake
    plant = MultibodyPlant(0.0)
    try:
        instances = Parser(plant).AddModelsFromString(text, "urdf")
    except RuntimeError as e:
        raise ValueError(f"cannot parse the URDF {str(path)!r}: {str(e).splitlines()[0]}") from None
    children = {plant.get_joint(j).child_body().name() for j in plant.GetJointIndices()}
    roots = [
        plant.get_body(b).name()
        for instance in instances
        for b in plant.GetBodyIndices(instance)
        if plant.get_body(b).name() not in children
    ]
    if base is None and roots:
        base = roots[0]  # the root link, unless the URDF welds it to "world" itself
    if base is not None and base not in children:
        if not plant.HasBodyNamed(base):
            raise ValueError(f"base: no link {base!r} in {str(path)!r}; links: {roots}")
        plant.WeldFrames(plant.world_frame(), plant.GetBodyByName(base).body_frame())
    if plant.num_actuators() == 0:
        for index in plant.GetJointIndices():
            joint = plant.get_joint(index)
            if joint.num_velocities() == 1:
                plant.AddJointActuator(f"{joint.name()}_actuator", joint)
    plant.Finalize()
    return plant


def load_log(path, plant) -> tuple[np.ndarray, np.ndarray, np.ndarray, dict]:
    """(t, x, u, info) of a log file for ``plant`` (see the module docstring).

    ``info`` says which joints the file left at rest. ValueError for a missing file,
    an unknown format or column, or wrong sizes (naming them).
    """
    path = Path(path)
    if not path.is_file():
        raise ValueError(f"log {str(path)!r} is not a file")
    nq, nv, nu = plant.num_positions(), plant.num_velocities(), plant.num_actuators()
    if path.suffix == ".npz":
        try:
            with np.load(path) as f:
                missing = [k for k in ("time", "q", "v", "commanded_actuation") if k not in f]
                if missing:
                    raise ValueError(
                        f"log {str(path)!r} lacks the arrays {missing} (expected "
                        "time, q, v, commanded_actuation)"
                    )
                t, q, v, u = (
                    np.asarray(f[k], dtype=float) for k in ("time", "q", "v", "commanded_actuation")
                )
        except (OSError, ValueError) as e:
            raise ValueError(
                str(e) if "lacks" in str(e) else f"cannot read the log {str(path)!r}: {e}"
            ) from None
        for name, a, k in (("q", q, nq), ("v", v, nv), ("commanded_actuation", u, nu)):
            if a.ndim != 2 or a.shape[1] != k:
                raise ValueError(
                    f"log {str(path)!r}: {name} must have {k} columns for this "
                    f"plant, got shape {a.shape}"
                )
        return t, np.hstack([q, v]), u, {"at_rest": []}
    if path.suffix == ".csv":
        return _load_csv(path, plant)
    raise ValueError(f"log {str(path)!r}: expected a .npz or .csv file")


def _load_csv(path, plant):
    from pydrake.multibody.tree import JointActuatorIndex

    with open(path, newline="") as f:
        reader = csv.reader(f)
        try:
            header = [h.strip() for h in next(reader)]
        except StopIteration:
            raise ValueError(f"log {str(path)!r} is empty") from None
        try:
            rows = np.array([[float(c) for c in row] for row in reader if row], dtype=float)
        except ValueError as e:
            raise ValueError(f"log {str(path)!r}: every cell must be a number ({e})") from None
    if rows.ndim != 2 or rows.shape[1] != len(header):
        raise ValueError(f"log {str(path)!r}: every row must have {len(header)} cells")
    if "time" not in header:
        raise ValueError(f"log {str(path)!r}: no 'time' column")
    nq = plant.num_positions()
    joints = {
        plant.get_joint(j).name(): plant.get_joint(j)
        for j in plant.GetJointIndices()
        if plant.get_joint(j).num_velocities() == 1
    }
    actuated = {
        plant.get_joint_actuator(JointActuatorIndex(a)).joint().name(): a
        for a in range(plant.num_actuators())
    }
    t = rows[:, header.index("time")]
    x = np.zeros((len(t), nq + plant.num_velocities()))
    u = np.zeros((len(t), plant.num_actuators()))
    seen = set()
    for column, name in enumerate(header):
        if name == "time":
            continue
        kind, _, joint = name.partition(":")
        if kind not in ("q", "v", "u") or not joint:
            raise ValueError(
                f"log {str(path)!r}: column {name!r} is not time, q:<joint>, v:<joint> or u:<joint>"
            )
        if kind == "u":
            if joint not in actuated:
                raise ValueError(
                    f"log {str(path)!r}: column {name!r}: no actuator drives a "
                    f"joint {joint!r}; actuated joints: {sorted(actuated)}"
                )
            u[:, actuated[joint]] = rows[:, column]
            continue
        if joint not in joints:
            raise ValueError(
                f"log {str(path)!r}: column {name!r}: no 1-dof joint {joint!r}; "
                f"joints: {sorted(joints)}"
            )
        j = joints[joint]
        index = j.position_start() if kind == "q" else nq + j.velocity_start()
        x[:, index] = rows[:, column]
        seen.add(joint)
    return t, x, u, {"at_rest": sorted(set(joints) - seen)}
