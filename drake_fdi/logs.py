"""Recorded logs and robot models from files, for offline analysis and the command line.

Log formats (:func:`load_log`): one recording, sampled at increasing times in seconds.

- ``.npz`` as ``drake-fdi simulate`` writes it: arrays ``time`` (N,), the true state
  ``q`` (N, nq) and ``v`` (N, nv) and the controller's ``commanded_actuation`` (N, nu),
  in the plant's order; with sensing also what a robot measures, ``q_measured``,
  ``v_measured`` and ``actuation_measured``. By default (``signals="auto"``) the measured
  signals are read when the log has them — they are all a robot has — and the true ones
  otherwise; ``signals="true"`` reads the true state, ``signals="measured"`` insists on
  the measured signals. A ``metadata`` entry with ``position_names`` (as simulate writes
  it) must name the plant's positions.
- ``.csv`` (UTF-8 text) with a header row naming the columns: ``time``, then
  ``q:<joint>`` and ``v:<joint>`` for the position and velocity of every 1-dof joint of
  the plant and ``u:<joint>`` for the actuation of the actuator that drives ``<joint>``
  (the plant's own names), in any order, each exactly once; one row per sample, every
  cell a number (``nan`` marks a lost measurement), e.g.::

      time,q:J1,q:J2,v:J1,v:J2,u:J1,u:J2
      0.000,-1.5708,0.0,0.0,0.0,0.0,0.0

  A joint without an actuator that the file leaves out (a gripper's finger, say) is an
  error unless ``at_rest`` names it: it is then taken at rest at its default position,
  and the result says so.

- a ROS 2 bag: a rosbag2 folder (``metadata.yaml`` beside its ``.mcap`` or ``.db3``
  storage) or a single ``.mcap`` (or ``.db3``) file of ``sensor_msgs/msg/JointState``
  messages, their joints mapped onto the plant's by name; ``bag`` (a
  :class:`BagOptions`) says which topic, what the effort is, which
  stamps and where the velocities come from (:func:`write_bag` writes one; needs
  ``pip install "drake_fdi[ros]"``).

Time stamps must be seconds: finite, strictly increasing, with a median sample period
between :data:`MIN_SAMPLE_PERIOD` (1e-5 s, 100 kHz) and :data:`MAX_SAMPLE_PERIOD` (1 s)
and no gap longer than 1 s (a log is one recording without pauses). Whole numbers a
step of 1 apart (0, 1, 2, …) are refused as what they look like: sample indices. Every
problem is a one-line ValueError naming the file and the array, column, line or sample.
"""

from __future__ import annotations

import csv
import io
import json
import os
import zipfile
import zlib
from pathlib import Path

import numpy as np

from drake_fdi._rosbag import (
    EFFORTS,
    JOINT_STATE,
    STAMPS,
    STORAGES,
    VELOCITIES,
    BagOptions,
    is_bag,
    write_bag,
    write_joint_states,
)
from drake_fdi._validation import check_choice, check_seconds

__all__ = [
    "EFFORTS",
    "JOINT_STATE",
    "MAX_SAMPLE_PERIOD",
    "MIN_SAMPLE_PERIOD",
    "SIGNALS",
    "STAMPS",
    "STORAGES",
    "VELOCITIES",
    "BagOptions",
    "is_bag",
    "load_log",
    "plant_from_urdf",
    "write_bag",
    "write_joint_states",
]

#: The shortest median sample period (s) of a plausible log (100 kHz).
MIN_SAMPLE_PERIOD = 1e-5
#: The longest sample period (s) of a plausible log, median or any gap.
MAX_SAMPLE_PERIOD = 1.0
#: What ``load_log(signals=...)`` may choose.
SIGNALS = ("auto", "measured", "true")

_MEASURED = ("q_measured", "v_measured", "actuation_measured")
_TRUE = ("q", "v", "commanded_actuation")
#: npz members that are not readable without pickle, or corrupt, or truncated.
_NPZ_ERRORS = (OSError, ValueError, EOFError, KeyError, zipfile.BadZipFile, zlib.error)


def plant_from_urdf(path, *, base: str | None = None):
    """A finalized, continuous MultibodyPlant of a URDF (or SDF) for the monitor:
    :func:`~drake_fdi.robot.robot_plant` of ``RobotConfig(model=path, base=base)``.

    Visual and collision geometry is dropped (the monitor needs inertias only). The
    ``base`` link (default: the URDF's root link when nothing welds it) is welded to the
    world; every revolute or prismatic joint without an actuator gets one, in joint order.

    Args:
        path: the ``.urdf`` or ``.sdf`` file.
        base: the link welded to the world (default: the root link).

    Raises:
        ValueError: a file that cannot be read or parsed, or a robot the method does not
            apply to (see :func:`~drake_fdi.robot.check_robot_plant`).
    """
    from drake_fdi.robot import RobotConfig, robot_plant

    try:
        return robot_plant(RobotConfig(model=str(path), base=base or ""))
    except ValueError as e:  # name the arguments, not the Scenario's fields
        message = str(e).replace("robot.model: ", "").replace("robot.base", "base")
        raise ValueError(message) from None


def load_log(
    path, plant, *, signals: str = "auto", at_rest=(), bag=None
) -> tuple[np.ndarray, np.ndarray, np.ndarray, dict]:
    """(t, x, u, info) of a log file for ``plant`` (see the module docstring).

    Args:
        path: the ``.npz`` or ``.csv`` file, or a ROS 2 bag (a rosbag2 folder with its
            ``metadata.yaml``, or a ``.mcap`` or ``.db3`` file).
        plant: the finalized MultibodyPlant the log is of.
        signals: which signals of an ``.npz`` log to read: ``"auto"`` (the measured ones
            when the log has them, else the true ones), ``"measured"`` or ``"true"``. A
            CSV log has one set of signals (``"auto"`` or ``"measured"``).
        at_rest: names of joints without an actuator that a CSV log (or a bag's
            messages) leaves out, to be taken at rest at their default positions (opt-in:
            otherwise an error).
        bag: how to read a bag (a :class:`BagOptions`; None: its
            defaults, topic ``/joint_states``, effort in N m, header stamps, the
            messages' velocities). Given for a file that is not a bag: an error.

    Returns:
        t (N,), x = [q, v] (N, nq + nv), u (N, nu), and ``info``: ``"signals"`` (what was
        read: ``"measured"``, ``"true"`` or ``"recorded"`` for a CSV or a bag), ``"arrays"`` (the
        arrays or columns read, in the order q, v, u), ``"description"`` (one line),
        ``"at_rest"`` (the joints taken at rest), ``"samples"``, ``"duration"`` (s) and
        ``"sample_period"`` (the median, s); of a bag also ``"mapping"``, the lines that
        say how its messages were read (:mod:`drake_fdi._rosbag`).

    Raises:
        TypeError: ``path`` is not a path, ``at_rest`` is not a sequence of names.
        ValueError: a missing, unreadable, corrupt or truncated file, an unknown
            format, a missing, unknown or repeated array or column, a ragged row, a cell
            that is not a number, wrong sizes, implausible time stamps, a bad
            ``signals`` or ``at_rest`` — naming the file and what is wrong where.
    """
    from drake_fdi._plant import check_plant

    if not isinstance(path, str | os.PathLike):
        raise TypeError(f"path must be a file path (str or os.PathLike), got {path!r}")
    check_plant(plant)
    signals = check_choice("signals", signals, SIGNALS)
    if isinstance(at_rest, str | bytes) or not all(isinstance(j, str) for j in at_rest):
        raise TypeError(
            f"at_rest must be a sequence of joint names (e.g. ('finger_joint1',)), got {at_rest!r}"
        )
    at_rest = tuple(at_rest)
    path = Path(path)
    if bag is not None and not isinstance(bag, BagOptions):
        raise TypeError(f"bag must be a drake_fdi.logs.BagOptions or None, got {bag!r}")
    if is_bag(path) and path.exists():
        return _load_bag(path, plant, signals, at_rest, bag)
    where = f"log {str(path)!r}"
    if bag is not None:
        raise ValueError(
            f"bag: {where} is not a ROS 2 bag (a rosbag2 folder with metadata.yaml, or a "
            ".mcap or .db3 file); bag options are for bags"
        )
    if not path.is_file():
        raise ValueError(f"{where} is not a file")
    suffix = path.suffix.lower()
    if suffix == ".npz":
        if at_rest:
            raise ValueError(
                f"at_rest {list(at_rest)}: an .npz log holds every joint of the plant "
                "(at_rest is for CSV logs that leave joints out)"
            )
        t, x, u, info = _load_npz(path, where, plant, signals)
        lines = None
    elif suffix == ".csv":
        if signals == "true":
            raise ValueError(
                f"signals='true': {where} is a CSV log, with one set of signals (its q:, v: "
                "and u: columns); the true state is in .npz logs of drake-fdi simulate"
            )
        t, x, u, info, lines = _load_csv(path, where, plant, at_rest)
    else:
        raise ValueError(
            f"{where}: expected a .npz or .csv file or a ROS 2 bag (a rosbag2 folder or a "
            f".mcap file), got {path.suffix or 'no'!r}"
        )
    period = _check_time(where, t, lines)
    info.update(samples=len(t), duration=float(t[-1] - t[0]), sample_period=period)
    return t, x, u, info


def _load_bag(path: Path, plant, signals: str, at_rest, bag):
    from drake_fdi._rosbag import read_bag

    if signals == "true":
        raise ValueError(
            f"signals='true': bag {str(path)!r} holds what the robot recorded, one set of "
            "signals; the true state is in .npz logs of drake-fdi simulate"
        )
    t, x, u, info = read_bag(path, plant, options=bag, at_rest=at_rest)
    period = _check_time(f"bag {str(path)!r}", t, info.pop("lines"), unit="message")
    info.update(samples=len(t), duration=float(t[-1] - t[0]), sample_period=period)
    return t, x, u, info


def _check_time(where: str, t: np.ndarray, lines, *, unit: str = "line") -> float:
    """The median sample period of plausible time stamps (see the module docstring).
    ``lines``: the file's line of each sample (a CSV's; a bag's message numbers, with
    ``unit="message"``), or None (an npz's: indices)."""

    def at(k: int) -> str:
        return f"sample {k}" if lines is None else f"{unit} {lines[k]}"

    if len(t) < 2:
        raise ValueError(f"{where} has {len(t)} sample(s): a log needs at least 2")
    bad = np.flatnonzero(~np.isfinite(t))
    if len(bad):
        raise ValueError(f"{where}: time must be finite; {at(bad[0])} is {t[bad[0]]}")
    step = np.diff(t)
    bad = np.flatnonzero(step <= 0)
    if len(bad):
        k = bad[0] + 1
        raise ValueError(
            f"{where}: time must increase; {at(k)} (t = {t[k]:.9g}) is not after "
            f"{at(k - 1)} (t = {t[k - 1]:.9g})"
        )
    period = float(np.median(step))
    check_seconds(t, f"{where}: time")
    if not MIN_SAMPLE_PERIOD <= period <= MAX_SAMPLE_PERIOD:
        raise ValueError(
            f"{where}: time must be in seconds, sampled every {MIN_SAMPLE_PERIOD:g} s to "
            f"{MAX_SAMPLE_PERIOD:g} s; its median sample period is {period:.6g} s"
            + (
                ": are the stamps in ms, us or ns?"
                if period > MAX_SAMPLE_PERIOD
                else ": are they in seconds?"
            )
        )
    k = int(np.argmax(step))
    if step[k] > MAX_SAMPLE_PERIOD:
        raise ValueError(
            f"{where}: time jumps by {step[k]:.6g} s from {at(k)} (t = {t[k]:.9g}) to "
            f"{at(k + 1)} (t = {t[k + 1]:.9g}), more than {MAX_SAMPLE_PERIOD:g} s (the median "
            f"period is {period:.3g} s): a log must be one recording without pauses"
        )
    return period


def _load_npz(path: Path, where: str, plant, signals: str):
    from drake_fdi._plant import position_names

    nq, nv, nu = plant.num_positions(), plant.num_velocities(), plant.num_actuators()
    try:
        with zipfile.ZipFile(path) as archive:
            bad = archive.testzip()  # every member's CRC: a corrupt log is refused whole
        if bad is not None:
            raise _LogError(f"{where} is corrupt: its member {bad!r} fails its CRC check")
        with np.load(path, allow_pickle=False) as f:
            names = set(f.files)
            measured = [k for k in _MEASURED if k in names]
            if signals == "measured" or (signals == "auto" and measured):
                read, kind = _MEASURED, "measured"
            else:
                read, kind = _TRUE, "true"
            missing = [k for k in ("time", *read) if k not in names]
            if missing:
                raise _lacks(where, missing, measured=measured, kind=kind)
            arrays = {k: f[k] for k in ("time", *read)}
            meta = _metadata_positions(f) if "metadata" in names else None
    except _NPZ_ERRORS as e:
        if isinstance(e, _LogError):
            raise ValueError(str(e)) from None
        if isinstance(e, OSError) and not isinstance(e, zipfile.BadZipFile):
            raise ValueError(f"cannot read the {where}: {e.strerror or e}") from None
        raise ValueError(
            f"{where} is not a readable .npz archive (empty, truncated or corrupt?): "
            f"{' '.join(str(e).split()) or type(e).__name__}"
        ) from None
    out = {}
    for name, a in arrays.items():
        try:
            out[name] = np.asarray(a, dtype=float)
        except (TypeError, ValueError):
            raise ValueError(f"{where}: array {name!r} must be numeric, got {a.dtype}") from None
    t = out["time"]
    if t.ndim != 1:
        raise ValueError(f"{where}: time must be a 1-D array, got shape {t.shape}")
    for name, k, what in zip(read, (nq, nv, nu), ("position", "velocity", "actuator"), strict=True):
        a = out[name]
        if a.ndim != 2 or a.shape != (len(t), k):
            raise ValueError(
                f"{where}: {name} must have shape ({len(t)}, {k}) for this plant (a row per "
                f"time stamp, a column per {what}), got {a.shape}"
            )
    if meta is not None and meta != position_names(plant):
        raise ValueError(
            f"{where} was recorded for the positions {meta}; the plant has "
            f"{position_names(plant)}: a log of another robot?"
        )
    if kind == "measured":
        description = "the measured signals q_measured, v_measured, actuation_measured"
    elif measured:
        description = "the true state q, v and commanded_actuation (not the measured signals)"
    else:
        description = "q, v and commanded_actuation (the log holds no measured signals)"
    info = {"signals": kind, "arrays": list(read), "description": description, "at_rest": []}
    return t, np.hstack([out[read[0]], out[read[1]]]), out[read[2]], info


class _LogError(ValueError):
    """A log's own error, raised inside the npz reader (not one of numpy's)."""


def _lacks(where, missing, *, measured, kind) -> _LogError:
    """The error for the arrays ``missing`` of an npz log (``measured``: those it has)."""
    if kind == "measured":
        return _LogError(
            f"{where} lacks the measured signals {missing} (drake-fdi simulate writes "
            "q_measured, v_measured and actuation_measured with sensing); read the true "
            "state instead with signals='true' (--true-state)"
            if not measured
            else f"{where} lacks the measured signals {missing} beside {measured}; read "
            "the true state instead with signals='true' (--true-state)"
        )
    return _LogError(
        f"{where} lacks the arrays {missing} (expected time, q, v, commanded_actuation"
        + (", or the measured signals" if not measured else "")
        + ")"
    )


def _metadata_positions(npz):
    """The position names in an npz log's metadata (as simulate writes it), or None."""
    try:
        data = json.loads(str(npz["metadata"]))
    except ValueError:  # not JSON, or not readable without pickle: not simulate's
        return None
    names = data.get("position_names") if isinstance(data, dict) else None
    if isinstance(names, list) and all(isinstance(n, str) for n in names):
        return names
    return None


def _read_csv_rows(path: Path, where: str) -> list[tuple[int, list[str]]]:
    """(line, cells) of each row of a CSV log; ValueError for what is not CSV text."""
    try:
        data = path.read_bytes()
    except OSError as e:
        raise ValueError(f"cannot read the {where}: {e.strerror or e}") from None
    if not data.strip():
        raise ValueError(f"{where} is empty")
    nul = data.find(b"\0")
    if nul >= 0:
        raise ValueError(f"{where} is not a text CSV file (a NUL byte at byte {nul}): binary data?")
    try:
        text = data.decode("utf-8-sig")
    except UnicodeDecodeError as e:
        raise ValueError(
            f"{where} is not UTF-8 text (byte {e.start} is {data[e.start]:#04x}): a CSV "
            "log must be text; binary data?"
        ) from None
    reader = csv.reader(io.StringIO(text, newline=""), strict=True)
    rows = []
    try:
        for row in reader:
            rows.append((reader.line_num, row))  # the line a row ends on
    except csv.Error as e:
        raise ValueError(f"{where}: line {reader.line_num}: {e}") from None
    return rows


def _csv_joints(plant, where):
    """{name: joint} of the plant's 1-dof joints; ValueError for joints a CSV cannot hold."""
    from drake_fdi._plant import _unique

    joints = [plant.get_joint(j) for j in plant.GetJointIndices()]
    for joint in joints:
        if joint.num_positions() > 1 or joint.num_velocities() > 1:
            raise ValueError(
                f"{where}: the plant's joint {joint.name()!r} has {joint.num_positions()} "
                f"positions and {joint.num_velocities()} velocities; a CSV log holds 1-dof "
                "joints only (use an .npz log)"
            )
    joints = [j for j in joints if j.num_velocities() == 1]
    names = _unique(
        [j.name() for j in joints], [plant.GetModelInstanceName(j.model_instance()) for j in joints]
    )
    return dict(zip(names, joints, strict=True))


def _load_csv(path: Path, where: str, plant, at_rest):
    from drake_fdi._plant import actuator_joint_names

    rows = _read_csv_rows(path, where)
    header = [h.strip() for h in rows[0][1]]
    rows = [(line, cells) for line, cells in rows[1:] if cells]
    joints = _csv_joints(plant, where)
    actuated = {name: a for a, name in enumerate(actuator_joint_names(plant))}
    seen: dict[str, list[int]] = {}
    for column, name in enumerate(header):
        seen.setdefault(name, []).append(column + 1)
    empty = seen.pop("", None)
    if empty:
        raise ValueError(f"{where}: the header's column {empty[0]} has no name")
    repeated = {name: cols for name, cols in seen.items() if len(cols) > 1}
    if repeated:
        listing = "; ".join(
            f"{n!r} (columns {', '.join(map(str, c))})" for n, c in repeated.items()
        )
        raise ValueError(f"{where}: columns named more than once: {listing}")
    for name in header:
        kind, _, joint = name.partition(":")
        if name == "time":
            continue
        if kind not in ("q", "v", "u") or not joint:
            raise ValueError(
                f"{where}: column {name!r} is not time, q:<joint>, v:<joint> or u:<joint>"
            )
        if kind == "u" and joint not in actuated:
            raise ValueError(
                f"{where}: column {name!r}: no actuator drives a joint {joint!r}; actuated "
                f"joints: {sorted(actuated)}"
            )
        if kind != "u" and joint not in joints:
            raise ValueError(
                f"{where}: column {name!r}: no 1-dof joint {joint!r}; joints: {sorted(joints)}"
            )
    for joint in at_rest:
        if joint not in joints:
            raise ValueError(
                f"at_rest: no 1-dof joint {joint!r} in the plant; joints: {sorted(joints)}"
            )
        if joint in actuated:
            raise ValueError(
                f"at_rest: joint {joint!r} is actuated: the log must hold its q:, v: and u: columns"
            )
        present = [c for c in (f"q:{joint}", f"v:{joint}") if c in seen]
        if present:
            raise ValueError(f"at_rest: joint {joint!r} is in {where} (columns {present})")
    needed = ["time"]
    needed += [f"{k}:{j}" for j in joints if j not in at_rest for k in ("q", "v")]
    needed += [f"u:{j}" for j in actuated]
    missing = [c for c in needed if c not in seen]
    if missing:
        hint = sorted({c.partition(":")[2] for c in missing} - set(actuated) - {"", "time"})
        raise ValueError(
            f"{where} lacks the columns {missing} (needed: time, q:<joint> and v:<joint> of "
            "every 1-dof joint, u:<joint> of every actuator)"
            + (
                f"; joints without an actuator may be taken at rest instead (at_rest, or "
                f"--at-rest JOINT): {hint}"
                if hint
                else ""
            )
        )
    if not rows:
        raise ValueError(f"{where} has a header and no rows of data")
    data = np.empty((len(rows), len(header)))
    for i, (line, cells) in enumerate(rows):
        if len(cells) != len(header):
            raise ValueError(
                f"{where}: line {line} has {len(cells)} cells, the header has {len(header)}"
            )
        for c, cell in enumerate(cells):
            try:
                data[i, c] = float(cell)
            except ValueError:
                raise ValueError(
                    f"{where}: line {line}, column {header[c]!r}: {cell.strip()!r} is not a number"
                ) from None
    nq = plant.num_positions()
    column = {name: c for c, name in enumerate(header)}
    t = data[:, column["time"]]
    x = np.zeros((len(t), nq + plant.num_velocities()))
    u = np.empty((len(t), plant.num_actuators()))
    for name, joint in joints.items():
        if name in at_rest:
            x[:, joint.position_start()] = joint.default_positions()[0]
            continue
        x[:, joint.position_start()] = data[:, column[f"q:{name}"]]
        x[:, nq + joint.velocity_start()] = data[:, column[f"v:{name}"]]
    for name, a in actuated.items():
        u[:, a] = data[:, column[f"u:{name}"]]
    description = "the recorded columns " + ", ".join(c for c in needed if c != "time")
    if at_rest:
        description += f"; taken at rest: {', '.join(at_rest)}"
    info = {
        "signals": "recorded",
        "arrays": [c for c in needed if c != "time"],
        "description": description,
        "at_rest": list(at_rest),
    }
    return t, x, u, info, [line for line, _ in rows]
