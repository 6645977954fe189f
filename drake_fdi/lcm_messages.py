"""Robot status messages on LCM ↔ the monitor's samples, and the verdict message.

A robot's driver publishes its state as an LCM status message at its control rate; Drake
ships the types of the Franka Panda's and the KUKA iiwa's (``drake.lcmt_panda_status``,
``drake.lcmt_iiwa_status``). :data:`STATUS_FORMATS` says which fields the monitor reads:

- ``panda``: positions ``joint_position``, velocities ``joint_velocity``, torque
  ``joint_torque_desired`` (commanded) or ``joint_torque`` (measured);
- ``iiwa``: positions ``joint_position_measured``, velocities
  ``joint_velocity_estimated``, torque −``joint_torque_commanded`` (commanded) or
  −``joint_torque_measured`` (measured).

The commanded torque is read by default: the energy balance compares the energy the
controller *asked for* with the energy the motion shows, and a torque sensor at the
joint sees what the actuator *delivers* — a balance on it cannot see an actuator's loss.
The iiwa's torques are negative with respect to Drake's conventions (its lcmtypes say
so): they are negated.

:class:`StatusCodec` decodes a whole batch of encoded messages at once (one numpy view
of the concatenated bytes, big-endian as LCM encodes them) and encodes a whole log the
same way; :class:`JointMap` puts the message's joints into the plant's state and
actuation; :func:`verdict_message` is the monitor's verdict as a Drake
``lcmt_drake_signal`` with named coordinates (:func:`verdict_coordinates`).
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from urllib.parse import urlsplit

import numpy as np

__all__ = [
    "STATUS_FORMATS",
    "JointMap",
    "StatusCodec",
    "StatusFormat",
    "check_lcm_url",
    "open_lcm",
    "status_format",
    "verdict_coordinates",
    "verdict_message",
]

#: The LCM scalar types a status message may hold, as numpy's big-endian dtypes.
_LCM_DTYPES = {
    "int8_t": "i1",
    "int16_t": ">i2",
    "int32_t": ">i4",
    "int64_t": ">i8",
    "float": ">f4",
    "double": ">f8",
    "boolean": "i1",
    "byte": "u1",
}
#: The torque fields the monitor may read (``torque=``).
TORQUES = ("commanded", "measured")
#: The LCM providers :func:`check_lcm_url` accepts.
LCM_PROVIDERS = ("memq", "udpm", "file")


@dataclass(frozen=True)
class StatusFormat:
    """Where a robot's status message keeps a sample.

    Args:
        name: the format's name (``"panda"``, ``"iiwa"``).
        type_name: the LCM type's name in the ``drake`` package.
        channel: the channel its driver publishes on by default.
        position: the field of the joint positions (rad, m).
        velocity: the field of the joint velocities.
        torque: {``"commanded"``/``"measured"``: the field of that torque}.
        torque_sign: +1, or −1 where the message's torques are negative with respect to
            Drake's conventions (the iiwa's).
        joint_names: the joints' conventional names, in the message's order (the
            names of Drake's and example-robot-data's models of the robot).
        fill: the other fields' values when a log is played: a field name, or
            ``"position"``/``"velocity"``/``"zero"``/a number.
    """

    name: str
    type_name: str
    channel: str
    position: str
    velocity: str
    torque: dict
    torque_sign: float
    joint_names: tuple[str, ...]
    fill: dict = field(default_factory=dict)

    @property
    def lcm_type(self):
        """The generated LCM class (``drake.lcmt_panda_status``, ...)."""
        import drake

        return getattr(drake, self.type_name)


#: The status messages the monitor reads.
STATUS_FORMATS = {
    "panda": StatusFormat(
        name="panda",
        type_name="lcmt_panda_status",
        channel="PANDA_STATUS",
        position="joint_position",
        velocity="joint_velocity",
        torque={"commanded": "joint_torque_desired", "measured": "joint_torque"},
        torque_sign=1.0,
        joint_names=tuple(f"panda_joint{i}" for i in range(1, 8)),
        fill={
            "joint_position_desired": "position",
            "joint_velocity_desired": "velocity",
            "joint_acceleration_desired": "zero",
            "joint_torque_external": "zero",
            "control_command_success_rate": 1.0,
            "robot_mode": 2,  # kMove
            "robot_utime": "utime",
            "control_mode": 4,  # CONTROL_MODE_TORQUE
        },
    ),
    "iiwa": StatusFormat(
        name="iiwa",
        type_name="lcmt_iiwa_status",
        channel="IIWA_STATUS",
        position="joint_position_measured",
        velocity="joint_velocity_estimated",
        torque={"commanded": "joint_torque_commanded", "measured": "joint_torque_measured"},
        torque_sign=-1.0,
        joint_names=tuple(f"iiwa_joint_{i}" for i in range(1, 8)),
        fill={
            "joint_position_commanded": "position",
            "joint_position_ipo": "position",
            "joint_torque_external": "zero",
        },
    ),
}


def status_format(message) -> StatusFormat:
    """The :class:`StatusFormat` named ``message`` (or ``message`` itself).

    Args:
        message: a key of :data:`STATUS_FORMATS` (``"panda"``, ``"iiwa"``; another is a
            ValueError), or a :class:`StatusFormat`, returned as it is.
    """
    if isinstance(message, StatusFormat):
        return message
    if message not in STATUS_FORMATS:
        raise ValueError(f"message must be one of {sorted(STATUS_FORMATS)}, got {message!r}")
    return STATUS_FORMATS[message]


class StatusCodec:
    """Whole batches of one status message type with ``num_joints`` joints.

    LCM encodes a message as its type's 8-byte fingerprint, then the fields in order,
    big-endian; with a fixed joint count every message has the same length, so a batch
    of them is one numpy record array (:attr:`dtype`).

    Args:
        message: a :class:`StatusFormat` or its name.
        num_joints: the joint count of the messages.
    """

    def __init__(self, message, num_joints: int):
        self.format = status_format(message)
        if isinstance(num_joints, bool) or not isinstance(num_joints, int | np.integer):
            raise ValueError(f"num_joints must be an integer, got {num_joints!r}")
        if not 0 < num_joints <= 1024:
            raise ValueError(f"num_joints must be in [1, 1024], got {num_joints}")
        self.num_joints = int(num_joints)
        cls = self.format.lcm_type
        self.fingerprint = cls._get_packed_fingerprint()
        fields = [("fingerprint", ">u8")]
        for name, kind, dims in zip(
            cls.__slots__, cls.__typenames__, cls.__dimensions__, strict=True
        ):
            if dims is None:
                fields.append((name, _LCM_DTYPES[kind]))
            else:
                fields.append((name, _LCM_DTYPES[kind], (self.num_joints,)))
        self.dtype = np.dtype(fields)
        self.size = self.dtype.itemsize
        self._fingerprint = int.from_bytes(self.fingerprint, "big")

    @staticmethod
    def header(message, buffer: bytes) -> tuple[int, int]:
        """(utime, num_joints) of one encoded message of type ``message``; ValueError for
        bytes that are not one (another type's fingerprint, too short).

        Args:
            message: the message type, a :class:`StatusFormat` or its name.
            buffer: the encoded message (bytes, bytearray or memoryview), of any joint
                count.
        """
        fmt = status_format(message)
        fingerprint = fmt.lcm_type._get_packed_fingerprint()
        if not isinstance(buffer, bytes | bytearray | memoryview):
            raise ValueError(f"message must be bytes, got {type(buffer).__name__}")
        buffer = bytes(buffer)
        if len(buffer) < 20 or buffer[:8] != fingerprint:
            raise ValueError(
                f"not an encoded {fmt.type_name} ({len(buffer)} bytes"
                + (", another type's fingerprint)" if len(buffer) >= 8 else ")")
            )
        utime = int.from_bytes(buffer[8:16], "big", signed=True)
        return utime, int.from_bytes(buffer[16:20], "big", signed=True)

    def decode(self, buffers) -> np.ndarray:
        """The record array of encoded messages ``buffers`` (each of :attr:`size` bytes);
        ValueError naming the first that is not a message of this type and joint count.

        Args:
            buffers: a sequence of encoded messages (bytes), e.g. as LCM handed them.
        """
        size = self.size
        for k, buffer in enumerate(buffers):
            if len(buffer) != size:  # one message a buffer, however the bytes add up
                raise ValueError(
                    f"message {k} of the batch is {len(buffer)} bytes, not {size} (one "
                    f"{self.format.type_name} with {self.num_joints} joints)"
                )
        data = np.frombuffer(b"".join(buffers), dtype=self.dtype)
        bad = np.flatnonzero(
            (data["fingerprint"] != self._fingerprint) | (data["num_joints"] != self.num_joints)
        )
        if len(bad):
            k = int(bad[0])
            raise ValueError(
                f"message {k} of the batch is not a {self.format.type_name} with "
                f"{self.num_joints} joints (num_joints = {int(data['num_joints'][k])})"
            )
        return data

    def arrays(self, data, torque: str = "commanded") -> tuple:
        """(utime (N,) int64, position, velocity, torque (N, num_joints) float) of a
        record array, in Drake's sign conventions.

        Args:
            data: a record array of :meth:`decode`.
            torque: which torque field to read, one of :data:`TORQUES`: ``"commanded"``
                or ``"measured"``.
        """
        fmt = self.format
        utime = data["utime"].astype(np.int64)
        position = data[fmt.position].astype(float)
        velocity = data[fmt.velocity].astype(float)
        tau = data[fmt.torque[torque]].astype(float)
        if fmt.torque_sign != 1.0:
            tau *= fmt.torque_sign
        return utime, position, velocity, tau

    def encode(self, utime, position, velocity, commanded, measured=None) -> list[bytes]:
        """Encoded messages, one per row of the arrays (Drake's sign conventions; the
        other fields as :attr:`StatusFormat.fill` says).

        Args:
            utime: the messages' ``utime`` (µs), (N,) integers.
            position, velocity: the joint positions and velocities (N, num_joints), or
                values that broadcast to that shape.
            commanded: the commanded torques (N m), likewise.
            measured: the measured torques, likewise; None: ``commanded``.
        """
        fmt = self.format
        utime = np.asarray(utime, dtype=np.int64).ravel()
        n = len(utime)
        shape = (n, self.num_joints)
        arrays = {
            "position": np.broadcast_to(np.asarray(position, dtype=float), shape),
            "velocity": np.broadcast_to(np.asarray(velocity, dtype=float), shape),
        }
        commanded = np.broadcast_to(np.asarray(commanded, dtype=float), shape)
        measured = commanded if measured is None else np.asarray(measured, dtype=float)
        data = np.zeros(n, dtype=self.dtype)
        data["fingerprint"] = self._fingerprint
        data["utime"] = utime
        data["num_joints"] = self.num_joints
        data[fmt.position] = arrays["position"]
        data[fmt.velocity] = arrays["velocity"]
        data[fmt.torque["commanded"]] = fmt.torque_sign * commanded
        data[fmt.torque["measured"]] = fmt.torque_sign * np.broadcast_to(measured, shape)
        for name, value in fmt.fill.items():
            if value == "utime":
                data[name] = utime
            elif value in arrays:
                data[name] = arrays[value]
            elif value != "zero":
                data[name] = value
        blob = data.tobytes()
        size = self.size
        return [blob[k * size : (k + 1) * size] for k in range(n)]


def _object_arrays(fmt: StatusFormat, message, torque: str):
    """(utime, num_joints, position, velocity, torque) of one decoded message object."""
    cls = fmt.lcm_type
    if not isinstance(message, cls):
        raise ValueError(
            f"message must be the bytes of a {fmt.type_name} or a {fmt.type_name}, got "
            f"{type(message).__name__}"
        )
    n = int(message.num_joints)
    out = []
    for name in (fmt.position, fmt.velocity, fmt.torque[torque]):
        values = np.asarray(getattr(message, name), dtype=float).ravel()
        if len(values) != n:
            raise ValueError(f"{fmt.type_name}.{name} has {len(values)} values, num_joints is {n}")
        out.append(values)
    out[2] = fmt.torque_sign * out[2]
    return int(message.utime), n, out[0], out[1], out[2]


class JointMap:
    """The message's joints in the plant: where each joint's position, velocity and
    torque go.

    The message carries no joint names: its joints are in a fixed order. They are the
    plant's joints named ``joint_map`` (in the message's order), or by default the
    format's conventional names (``panda_joint1``… for the Panda, ``iiwa_joint_1``…
    for the iiwa) when the plant has them all, or else the joints the plant's actuators
    drive, in actuator order. Plant joints that are not in the message (the Panda
    plant's two fingers) are held at rest, q = 0 and v = 0, with zero actuation: the
    map says so (:meth:`describe`).

    Args:
        plant: the finalized MultibodyPlant (1-dof joints).
        message: a :class:`StatusFormat` or its name.
        joint_map: the plant's joint names in the message's order, or None.

    Raises:
        ValueError: an unknown or repeated joint name, a joint with more than one
            degree of freedom, an actuator on a joint held at rest that the message
            has not got — naming ``joint_map`` and the plant's joints.
    """

    def __init__(self, plant, message="panda", joint_map=None):
        from pydrake.multibody.tree import JointActuatorIndex

        from drake_fdi.logs import _csv_joints

        self.format = fmt = status_format(message)
        joints = _csv_joints(plant, "joint_map: the plant")
        self.plant_joints = list(joints)
        if joint_map is not None:
            if isinstance(joint_map, str) or not all(isinstance(j, str) for j in joint_map):
                raise ValueError(
                    f"joint_map must be a sequence of the plant's joint names, got {joint_map!r}"
                )
            names = list(joint_map)
            unknown = [n for n in names if n not in joints]
            if unknown:
                raise ValueError(
                    f"joint_map: no 1-dof joint {unknown[0]!r} in the plant; its joints: "
                    f"{self.plant_joints}"
                )
            repeated = sorted({n for n in names if names.count(n) > 1})
            if repeated:
                raise ValueError(f"joint_map names {repeated[0]!r} more than once")
            if not names:
                raise ValueError("joint_map must name at least one joint")
            self.how = "as given (joint_map)"
        elif all(n in joints for n in fmt.joint_names):
            names = list(fmt.joint_names)
            self.how = f"by name (the {fmt.name} message's joints)"
        else:
            from drake_fdi._plant import actuator_joint_names

            names = actuator_joint_names(plant)
            self.how = "in the plant's actuator order"
        self.names = tuple(names)
        self.num_joints = len(names)
        nq = plant.num_positions()
        self.q_index = np.array([joints[n].position_start() for n in names], dtype=int)
        self.v_index = nq + np.array([joints[n].velocity_start() for n in names], dtype=int)
        self.at_rest = tuple(n for n in joints if n not in self.names)
        column = {n: i for i, n in enumerate(self.names)}
        self.actuator_column = np.full(plant.num_actuators(), -1, dtype=int)
        for a in range(plant.num_actuators()):
            joint = plant.get_joint_actuator(JointActuatorIndex(a)).joint()
            name = next(n for n, j in joints.items() if j.index() == joint.index())
            self.actuator_column[a] = column.get(name, -1)
        self.nx = nq + plant.num_velocities()
        self.nu = plant.num_actuators()
        self._driven = np.flatnonzero(self.actuator_column >= 0)

    def check_num_joints(self, num_joints: int, *, where: str = "the message") -> None:
        """ValueError unless the message's joint count is the map's.

        Args:
            num_joints: the message's ``num_joints``.
            where: what the error says has that count (e.g. ``"the first message on
                PANDA_STATUS"``).
        """
        if num_joints != self.num_joints:
            raise ValueError(
                f"{where} has num_joints = {num_joints}; the monitor maps "
                f"{self.num_joints} joints {self.how}: {', '.join(self.names)} (is the "
                "plant the robot that publishes, and the message type its driver's? give "
                "joint_map, or --joints, to map the message's joints)"
            )

    def samples(self, position, velocity, torque) -> tuple[np.ndarray, np.ndarray]:
        """(x, u) of the message arrays (N, num_joints): x = [q; v] (N, nq + nv) with
        the joints not in the message at rest, u (N, nu) in the plant's actuator order.

        Args:
            position, velocity, torque: (N, num_joints) arrays in the message's joint
                order and Drake's sign conventions (:meth:`StatusCodec.arrays`).
        """
        n = len(position)
        x = np.zeros((n, self.nx))
        x[:, self.q_index] = position
        x[:, self.v_index] = velocity
        u = np.zeros((n, self.nu))
        u[:, self._driven] = torque[:, self.actuator_column[self._driven]]
        return x, u

    def message_arrays(self, x, u) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(position, velocity, torque) (N, num_joints) of the plant's samples: the
        inverse of :meth:`samples` (a joint without an actuator gets torque 0).

        Args:
            x: the plant's states [q; v] (N, nq + nv).
            u: its actuations (N, nu), in actuator order.
        """
        x = np.asarray(x, dtype=float)
        u = np.asarray(u, dtype=float)
        torque = np.zeros((len(x), self.num_joints))
        torque[:, self.actuator_column[self._driven]] = u[:, self._driven]
        return x[:, self.q_index], x[:, self.v_index], torque

    def describe(self) -> str:
        """One line: which plant joint each message joint is, and what is held at rest."""
        text = (
            f"{self.format.name} message joints 1..{self.num_joints} -> "
            f"{', '.join(self.names)} ({self.how})"
        )
        if self.at_rest:
            text += (
                f"; not in the message, held at rest (q = 0, v = 0, no actuation): "
                f"{', '.join(self.at_rest)}"
            )
        return text


# -- the verdict message ---------------------------------------------------------------
#: The verdict's coordinates before the per-pattern ones (see :func:`verdict_coordinates`).
VERDICT_HEAD = (
    "time",
    "detected",
    "detection_time",
    "status",
    "valid",
    "fault_energy",
    "residual",
    "threshold",
    "stale",
    "backlog",
    "samples",
    "dropped",
    "discarded",
    "run",
)


def verdict_coordinates(labels) -> list[str]:
    """The ``coord`` names of the verdict message, in order: :data:`VERDICT_HEAD`, then
    ``isolated:<label>`` and ``magnitude:<label>`` for each pattern label.

    Args:
        labels: the monitor's pattern labels, in its order (e.g. ``"J1-f1"``); empty
            without an isolator.
    """
    labels = list(labels)
    return [*VERDICT_HEAD, *(f"isolated:{lab}" for lab in labels)] + [
        f"magnitude:{lab}" for lab in labels
    ]


def verdict_message(coordinates, values, timestamp_ms: int):
    """A ``drake.lcmt_drake_signal`` with ``coord`` = ``coordinates``, ``val`` =
    ``values`` and ``timestamp`` (ms).

    Args:
        coordinates: the names, :func:`verdict_coordinates`'s.
        values: one number per coordinate (ValueError otherwise).
        timestamp_ms: the message's ``timestamp`` (ms), taken as an integer.
    """
    from drake import lcmt_drake_signal

    values = [float(v) for v in values]
    if len(values) != len(coordinates):
        raise ValueError(f"values must have {len(coordinates)} entries, got {len(values)}")
    message = lcmt_drake_signal()
    message.dim = len(values)
    message.val = values
    message.coord = list(coordinates)
    message.timestamp = int(timestamp_ms)
    return message


# -- LCM URLs --------------------------------------------------------------------------
def check_lcm_url(url: str, *, flag: str = "lcm_url") -> str:
    """``url`` if DrakeLcm can open it; ValueError naming ``flag`` otherwise.

    DrakeLcm itself prints an error and carries on with a dead object for an unknown
    provider or an unreadable log, so the URL is checked first: ``memq://`` (one
    process), ``udpm://GROUP:PORT?ttl=N`` (a robot's network), ``file:///PATH`` (an
    LCM log: read, or written with ``?mode=w``; a folder that exists, a file that can
    be read and starts with an LCM event's sync word 0xEDA1DA01 — an empty file, an
    ``.npz`` or garbage is refused, not listened to forever).

    Args:
        url: the LCM URL; ``file://`` takes ``?mode=r`` (the default), ``w`` or ``a``.
        flag: what the errors name it by (e.g. ``--lcm-url``).
    """
    if not isinstance(url, str) or not url:
        raise ValueError(
            f"{flag} must be an LCM URL (memq://, udpm://..., file:///...), got {url!r}"
        )
    parts = urlsplit(url)
    if parts.scheme not in LCM_PROVIDERS:
        raise ValueError(
            f"{flag} {url!r}: unknown LCM provider {parts.scheme or '(none)'!r}; expected "
            "memq:// (one process), udpm://GROUP:PORT?ttl=N (a network) or file:///PATH "
            "(an LCM log)"
        )
    if parts.scheme == "file":
        path = parts.path
        if not path:
            raise ValueError(f"{flag} {url!r}: a file URL needs a path (file:///PATH)")
        options = dict(p.partition("=")[::2] for p in parts.query.split("&") if p)
        mode = options.get("mode", "r")
        if mode not in ("r", "w", "a"):
            raise ValueError(f"{flag} {url!r}: mode must be r, w or a, got {mode!r}")
        if mode == "r":
            if not os.path.isfile(path):
                raise ValueError(f"{flag} {url!r}: no LCM log {path!r} to read")
            if not os.access(path, os.R_OK):
                raise ValueError(f"{flag} {url!r}: {path!r} cannot be read")
            _check_lcm_log(path, f"{flag} {url!r}")
        else:
            folder = os.path.dirname(os.path.abspath(path))
            if not os.path.isdir(folder):
                raise ValueError(f"{flag} {url!r}: no folder {folder!r} to write the log into")
            if os.path.isdir(path):
                raise ValueError(f"{flag} {url!r}: {path!r} is a folder")
            if not os.access(folder, os.W_OK):
                raise ValueError(f"{flag} {url!r}: {folder!r} cannot be written")
    return url


#: The first 4 bytes of every event of an LCM log (big-endian), its first one included.
LCM_LOG_SYNC = b"\xed\xa1\xda\x01"


def count_lcm_log_events(path) -> int:
    """The whole events of an LCM log file: each is the sync word, an event number and a
    time (8 bytes each), the channel's and the data's lengths (4 each), the channel and the
    data; a torn last event (a full disk) is not counted."""
    count = 0
    with open(path, "rb") as f:
        data = f.read()
    at, end = 0, len(data)
    while at + 28 <= end and data[at : at + 4] == LCM_LOG_SYNC:
        channel = int.from_bytes(data[at + 20 : at + 24], "big")
        size = int.from_bytes(data[at + 24 : at + 28], "big")
        at += 28 + channel + size
        if at > end:
            break
        count += 1
    return count


def lcm_log_path(url: str) -> str | None:
    """The file a ``file://`` LCM URL names, None for other providers."""
    parts = urlsplit(url)
    return parts.path if parts.scheme == "file" else None


def _check_lcm_log(path: str, where: str) -> None:
    """ValueError unless ``path`` starts as an LCM log does: with an event's sync word
    (LCM itself only prints "Failed to read first event from log" and then delivers
    nothing, so a listener would wait forever)."""
    try:
        with open(path, "rb") as f:
            head = f.read(len(LCM_LOG_SYNC))
    except OSError as e:
        raise ValueError(f"{where}: {path!r} cannot be read ({e.strerror or e})") from None
    if head != LCM_LOG_SYNC:
        what = "it is empty" if not head else f"it starts with 0x{head.hex().upper()}"
        raise ValueError(
            f"{where}: {path!r} is not an LCM log ({what}; an LCM log's events start with "
            "the sync word 0xEDA1DA01)"
        )


def open_lcm(url: str, *, flag: str = "lcm_url"):
    """A ``pydrake.lcm.DrakeLcm`` on a checked URL (:func:`check_lcm_url`).

    Args:
        url, flag: as for :func:`check_lcm_url`.
    """
    from pydrake.lcm import DrakeLcm

    return DrakeLcm(check_lcm_url(url, flag=flag))
