"""Recorded logs played onto LCM as a robot's status stream, optionally with a fault.

:func:`read_recording` reads a log as the status messages carry it — per message joint
q, q̇ and the commanded and measured torques — from an ``.npz`` or CSV log of a plant
(:func:`~drake_fdi.logs.load_log`) or from a recorded run in plain text (a folder with
``time.txt``, ``positions.txt``, ``velocity.txt`` and ``torques.txt``, 7 joints, as
the shared Panda run of Gaz et al. 2019). :class:`InjectedFault` changes the
*commanded* torque of one joint after an onset so that a faulty actuator would deliver
what was recorded: the motion and the measured torque stay as they were, and the
monitor, reading the commanded torque, sees the actuator's loss. :func:`play` publishes
a recording at its own timing (or as fast as possible), :func:`write_recording_bag`
writes it into a ROS 2 bag instead; ``drake-fdi play`` is them on the command line. A
ROS 2 bag is read as a log (:func:`~drake_fdi.logs.load_log`).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from drake_fdi._validation import check_finite_nonnegative, check_range
from drake_fdi.lcm_messages import StatusCodec, status_format

__all__ = [
    "INJECTIONS",
    "InjectedFault",
    "Recording",
    "parse_injection",
    "play",
    "read_recording",
    "write_recording_bag",
]

#: The text files of a recorded run in plain text (one number per line, joint after
#: joint for each sample).
TEXT_RUN_FILES = ("time.txt", "positions.txt", "velocity.txt", "torques.txt")
#: The joint count of a plain-text run.
TEXT_RUN_JOINTS = 7
#: The faults :class:`InjectedFault` injects.
INJECTIONS = ("efficiency", "resistance")


@dataclass(frozen=True)
class Recording:
    """A log as a robot's status messages carry it, per message joint.

    Attributes:
        time: sample times (N,), s, increasing.
        position, velocity: (N, n) joint positions and velocities.
        commanded: (N, n) the commanded torques (what the controller asked).
        measured: (N, n) the measured joint torques (what the joints felt).
        joint_names: the n joints, in the message's order.
        source: one line: what was read.
        notes: the lines that say how a ROS 2 bag's messages were read (topic, stamps,
            joints, velocity, effort); empty for other logs.
    """

    time: np.ndarray
    position: np.ndarray
    velocity: np.ndarray
    commanded: np.ndarray
    measured: np.ndarray
    joint_names: tuple[str, ...]
    source: str
    notes: tuple[str, ...] = ()

    @property
    def num_joints(self) -> int:
        return len(self.joint_names)

    @property
    def duration(self) -> float:
        return float(self.time[-1] - self.time[0]) if len(self.time) else 0.0


def read_recording(
    path,
    *,
    plant=None,
    message="panda",
    joint_map=None,
    signals: str = "auto",
    at_rest=(),
    bag=None,
) -> Recording:
    """The recording of a log file or a plain-text run folder.

    Args:
        path: an ``.npz`` or ``.csv`` log or a ROS 2 bag of ``plant``
            (:func:`~drake_fdi.logs.load_log`), or a folder with :data:`TEXT_RUN_FILES`
            (7 joints; its torques are the joints' measured torques, put in both torque
            fields).
        plant: the robot of an ``.npz`` or CSV log or a bag (not needed for a text run).
        message: the status message the joints are mapped for (``"panda"``, ``"iiwa"``).
        joint_map: the plant's joint names in the message's order
            (:class:`~drake_fdi.lcm_messages.JointMap`).
        signals, at_rest: as for :func:`~drake_fdi.logs.load_log`.
        bag: how to read a bag (:class:`~drake_fdi.logs.BagOptions`), as for
            :func:`~drake_fdi.logs.load_log`.

    Returns:
        The :class:`Recording`. A log's u (the commanded actuation of a simulation's
        true signals, or what the log holds) is its commanded and its measured torque.

    Raises:
        ValueError: a missing or unreadable file, ragged or non-numeric data, times
            that do not increase — naming the file.
    """
    from drake_fdi.logs import is_bag

    fmt = status_format(message)
    path = Path(path)
    if path.is_dir() and not is_bag(path):
        return _read_text_run(path, fmt)
    if plant is None:
        raise ValueError(
            f"plant: a log file ({str(path)!r}) is read for a plant (a folder of text files is not)"
        )
    from drake_fdi.lcm_messages import JointMap
    from drake_fdi.logs import load_log

    t, x, u, info = load_log(path, plant, signals=signals, at_rest=at_rest, bag=bag)
    joints = JointMap(plant, fmt, joint_map)
    q, v, tau = joints.message_arrays(x, u)
    return Recording(
        time=t,
        position=q,
        velocity=v,
        commanded=tau,
        measured=tau.copy(),
        joint_names=joints.names,
        source=f"{path}: {info['description']} ({len(t)} samples, {info['duration']:.4g} s)",
        notes=tuple(info.get("mapping", ())),
    )


def _read_text_run(folder: Path, fmt) -> Recording:
    missing = [name for name in TEXT_RUN_FILES if not (folder / name).is_file()]
    if missing:
        raise ValueError(
            f"{str(folder)!r} is a folder without {missing} (a run in plain text has "
            f"{', '.join(TEXT_RUN_FILES)})"
        )
    arrays = {}
    for name in TEXT_RUN_FILES:
        where = str(folder / name)
        try:
            values = np.loadtxt(folder / name, dtype=float, ndmin=1)
        except (OSError, ValueError) as e:
            raise ValueError(f"cannot read {where!r}: {' '.join(str(e).split())}") from None
        if values.ndim != 1:
            raise ValueError(f"{where!r} must hold one number per line, got {values.shape}")
        arrays[name] = values
    t = arrays["time.txt"]
    n = len(t)
    out = {}
    for name in TEXT_RUN_FILES[1:]:
        values = arrays[name]
        if len(values) != TEXT_RUN_JOINTS * n:
            raise ValueError(
                f"{str(folder / name)!r} holds {len(values)} numbers; {TEXT_RUN_JOINTS} per "
                f"sample of time.txt ({n} samples) are {TEXT_RUN_JOINTS * n}"
            )
        out[name] = values.reshape(n, TEXT_RUN_JOINTS)
    if n < 2 or not np.all(np.isfinite(t)) or not np.all(np.diff(t) > 0):
        raise ValueError(f"{str(folder / 'time.txt')!r}: time must be finite and increase")
    tau = out["torques.txt"]
    names = fmt.joint_names if len(fmt.joint_names) == TEXT_RUN_JOINTS else ()
    names = names or tuple(f"joint{i}" for i in range(1, TEXT_RUN_JOINTS + 1))
    return Recording(
        time=t - t[0],
        position=out["positions.txt"],
        velocity=out["velocity.txt"],
        commanded=tau,
        measured=tau.copy(),
        joint_names=tuple(names),
        source=f"{folder}: a run in plain text ({n} samples, {t[-1] - t[0]:.4g} s; its "
        "torques, the joints' measured torques, in both torque fields)",
    )


@dataclass(frozen=True)
class InjectedFault:
    """A fault injected into a played recording: after ``start`` (until ``end``) the
    commanded torque of ``joint`` is what the faulty actuator needs to deliver the
    recorded torque τ, so the recorded motion and the measured torque stay as they were.

    Args:
        kind: ``"efficiency"``: the actuator delivers (1 − K) of its command, the
            command becomes τ/(1 − K); ``"resistance"``: a resistance K sgn_ε(q̇) at the
            joint, the command becomes τ + K sgn_ε(q̇).
        joint: the 0-based index of the message's joint.
        magnitude: K: a fraction in (0, 1) for ``efficiency``, N m (> 0) for
            ``resistance``.
        start: the onset (s on the recording's time axis).
        end: when it stops (s, > start), or None.
        velocity_tolerance: ε of sgn_ε(q̇) = tanh(q̇/ε) (``resistance``).
    """

    kind: str
    joint: int
    magnitude: float
    start: float = 0.0
    end: float | None = None
    velocity_tolerance: float = 1e-2

    def __post_init__(self):
        if self.kind not in INJECTIONS:
            raise ValueError(f"kind must be one of {INJECTIONS}, got {self.kind!r}")
        if isinstance(self.joint, bool) or not isinstance(self.joint, int) or self.joint < 0:
            raise ValueError(f"joint must be a 0-based joint index, got {self.joint!r}")
        if self.kind == "efficiency":
            check_range("magnitude", self.magnitude, 0.0, 1.0)
            if not self.magnitude < 1.0:
                raise ValueError(
                    f"magnitude must be < 1 for a loss of efficiency (K = 1: the actuator "
                    f"delivers nothing, no command makes the recorded torque), got "
                    f"{self.magnitude!r}"
                )
        else:
            check_range("magnitude", self.magnitude, 0.0, 1e6)
        check_finite_nonnegative("start", self.start)
        if self.end is not None and not self.end > self.start:
            raise ValueError(f"end must be > start ({self.start!r} s), got {self.end!r}")
        check_range("velocity_tolerance", self.velocity_tolerance, 0.0, 1e3)

    def describe(self, joint_names=None) -> str:
        """One line saying what is injected, where and when (for the command's output).

        Args:
            joint_names: the message's joint names, to name ``joint`` beside its index;
                None (or too short): the index alone.
        """
        name = f"joint {self.joint}"
        if joint_names is not None and self.joint < len(joint_names):
            name += f" ({joint_names[self.joint]})"
        what = (
            f"loss of efficiency K = {self.magnitude:g} (command = recorded torque / (1 - K))"
            if self.kind == "efficiency"
            else f"increased resistance K = {self.magnitude:g} N m (command = recorded torque + "
            "K sgn(v))"
        )
        until = "" if self.end is None else f" until t = {self.end:g} s"
        return f"{what} on {name} from t = {self.start:g} s{until}"

    def apply(self, recording: Recording) -> Recording:
        """The recording with the commanded torque changed (a new Recording).

        Args:
            recording: the :class:`Recording` played; ``joint`` must be one of its
                joints (ValueError otherwise). Its samples at t ≥ ``start`` (and
                < ``end``) are changed; it is not modified itself.
        """
        if self.joint >= recording.num_joints:
            raise ValueError(
                f"joint must be < {recording.num_joints} (the recording's joints: "
                f"{', '.join(recording.joint_names)}), got {self.joint}"
            )
        t = recording.time
        on = t >= self.start
        if self.end is not None:
            on &= t < self.end
        commanded = recording.commanded.copy()
        j = self.joint
        if self.kind == "efficiency":
            commanded[on, j] = commanded[on, j] / (1.0 - self.magnitude)
        else:
            sign = np.tanh(recording.velocity[on, j] / self.velocity_tolerance)
            commanded[on, j] = commanded[on, j] + self.magnitude * sign
        return replace(recording, commanded=commanded)


def parse_injection(text: str, joint_names=(), *, flag: str = "--inject") -> InjectedFault:
    """An :class:`InjectedFault` from ``KIND:joint=J:magnitude=K[:start=S][:end=E]``
    (``joint``: a 0-based index, as ``drake-fdi simulate --fault``, or a joint's name;
    ``fraction=`` is ``magnitude=`` for ``efficiency``).

    Args:
        text: the injection, ``KIND`` (``efficiency`` or ``resistance``) then
            ``FIELD=VALUE`` parts, each at most once: ``joint`` and ``magnitude`` are
            needed, ``start``, ``end`` (and ``velocity_tolerance`` for ``resistance``)
            optional (:class:`InjectedFault`).
        joint_names: the recording's joint names: ``joint=`` may name one, and an index
            must be one of theirs; empty: any index (checked by
            :meth:`InjectedFault.apply`).
        flag: what the errors name first (with ``text``).
    """
    where = f"{flag} {text!r}"
    parts = [p.strip() for p in str(text).split(":")]
    kind = parts[0]
    if kind not in INJECTIONS:
        raise ValueError(f"{where}: unknown kind {kind!r}; expected one of {', '.join(INJECTIONS)}")
    fields: dict = {}
    for part in parts[1:]:
        key, sep, value = (s.strip() for s in part.partition("="))
        if not sep:
            raise ValueError(f"{where}: {part!r} is not FIELD=VALUE")
        if key == "fraction" and kind == "efficiency":
            key = "magnitude"
        known = ("joint", "magnitude", "start", "end") + (
            ("velocity_tolerance",) if kind == "resistance" else ()
        )
        if key not in known:
            raise ValueError(f"{where}: unknown field {key!r}; expected {', '.join(known)}")
        if key in fields:
            raise ValueError(f"{where}: {key}= given twice")
        if key == "joint":
            names = list(joint_names)
            if value in names:
                fields[key] = names.index(value)
                continue
            try:
                fields[key] = int(value)
            except ValueError:
                listing = ", ".join(f"{i} ({n})" for i, n in enumerate(names))
                raise ValueError(
                    f"{where}: joint must be a 0-based index or a joint's name ({listing}), "
                    f"got {value!r}"
                ) from None
            if names and not 0 <= fields[key] < len(names):
                listing = ", ".join(f"{i} ({n})" for i, n in enumerate(names))
                raise ValueError(f"{where}: joint must be one of {listing}, got {value}")
            continue
        try:
            fields[key] = float(value)
        except ValueError:
            raise ValueError(f"{where}: {key} must be a number, got {value!r}") from None
        if not math.isfinite(fields[key]):
            raise ValueError(f"{where}: {key} must be finite, got {value!r}")
    for needed in ("joint", "magnitude"):
        if needed not in fields:
            raise ValueError(f"{where}: give {needed}=")
    try:
        return InjectedFault(kind=kind, **fields)
    except ValueError as e:
        raise ValueError(f"{where}: {e}") from None


def utimes(recording: Recording, utime_start: int = 0) -> np.ndarray:
    """The messages' ``utime`` (µs): ``utime_start`` + the recording's time in µs."""
    stamps = int(utime_start) + np.round(recording.time * 1e6).astype(np.int64)
    close = np.flatnonzero(np.diff(stamps) <= 0)
    if len(close):
        k = int(close[0])
        raise ValueError(
            f"time: samples {k} and {k + 1} are less than 1 µs apart ({recording.time[k]!r}, "
            f"{recording.time[k + 1]!r} s): utime (µs) cannot tell them apart"
        )
    return stamps


def play(
    recording: Recording,
    lcm,
    *,
    channel: str | None = None,
    message="panda",
    rate: float | None = 1.0,
    utime_start: int = 0,
    stop=None,
    chunk: int = 4096,
) -> dict:
    """Publishes ``recording`` on ``lcm`` as status messages.

    Args:
        recording: what to play (:func:`read_recording`, perhaps with an
            :class:`InjectedFault` applied).
        lcm: a ``pydrake.lcm.DrakeLcm``.
        channel: the channel (default the message's, e.g. ``PANDA_STATUS``).
        message: ``"panda"`` or ``"iiwa"``.
        rate: play speed (1: the recording's own timing), or None: as fast as possible.
        utime_start: the first message's ``utime`` (µs) minus the recording's first time.
        stop: a callable, checked between messages: True stops the play.
        chunk: messages encoded at a time.

    Returns:
        {"messages", "duration" (s of the recording played), "wall" (s),
        "max_late" (s: the largest delay of a message behind its time)}.
    """
    fmt = status_format(message)
    channel = channel or fmt.channel
    if rate is not None:
        rate = check_range("rate", rate, 0.0, 1e6)
    if not isinstance(chunk, int) or chunk < 1:
        raise ValueError(f"chunk must be an integer >= 1, got {chunk!r}")
    codec = StatusCodec(fmt, recording.num_joints)
    stamps = utimes(recording, utime_start)
    t = recording.time
    n = len(t)
    start = time.perf_counter()
    max_late, sent = 0.0, 0
    publish = lcm.Publish
    for first in range(0, n, chunk):
        last = min(n, first + chunk)
        block = slice(first, last)
        messages = codec.encode(
            stamps[block],
            recording.position[block],
            recording.velocity[block],
            recording.commanded[block],
            recording.measured[block],
        )
        due = None if rate is None else start + (t[block] - t[0]) / rate
        for k, data in enumerate(messages):
            if stop is not None and stop():
                return _played(sent, t, start, max_late)
            if due is not None:
                wait = due[k] - time.perf_counter()
                if wait > 0:
                    time.sleep(wait)
                else:
                    max_late = max(max_late, -wait)
            publish(channel, data)
            sent += 1
    return _played(sent, t, start, max_late)


def write_recording_bag(
    recording: Recording,
    path,
    *,
    storage: str = "mcap",
    topic: str = "/joint_states",
    command_topic: str | None = None,
    start_ns: int = 0,
) -> dict:
    """Writes ``recording`` into a new ROS 2 bag of JointState messages, whole or not at
    all (:func:`~drake_fdi.logs.write_joint_states`): what :func:`play` publishes, as a
    driver would have recorded it.

    Args:
        recording: what to write (perhaps with an :class:`InjectedFault` applied).
        path: the new bag: a folder, or a ``.mcap`` file.
        storage: ``"mcap"`` or ``"sqlite3"`` (a folder's).
        topic: the messages' topic: the joints' names, positions, velocities and, as
            effort, the *commanded* torque (what the monitor reads as u; with
            ``command_topic`` the measured torque).
        command_topic: None, or a second topic for the commanded torque (its messages'
            effort), the first then carrying the measured torque.
        start_ns: the stamp (ns since 1970) of the recording's time 0.

    Returns:
        {"messages", "duration" (s of the recording), "wall" (s)}.
    """
    from drake_fdi.logs import write_joint_states

    start = time.perf_counter()
    t = recording.time
    write_joint_states(
        path,
        t - t[0],
        recording.joint_names,
        recording.position,
        recording.velocity,
        recording.commanded if command_topic is None else recording.measured,
        storage=storage,
        topic=topic,
        command=None if command_topic is None else recording.commanded,
        command_topic=command_topic or "/joint_commands",
        start_ns=start_ns,
    )
    return {
        "messages": len(t),
        "duration": recording.duration,
        "wall": time.perf_counter() - start,
    }


def _played(sent, t, start, max_late) -> dict:
    return {
        "messages": sent,
        "duration": float(t[sent - 1] - t[0]) if sent else 0.0,
        "wall": time.perf_counter() - start,
        "max_late": max_late,
    }
