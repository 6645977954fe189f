"""ROS 2 bags of ``sensor_msgs/msg/JointState``: read as logs, written from logs.

:mod:`drake_fdi.logs` exports what is public here (:class:`BagOptions`,
:func:`write_bag`, :func:`write_joint_states`, :func:`is_bag` and the constants);
:func:`~drake_fdi.logs.load_log` reads a bag through :func:`read_bag`.

A rosbag2 is a folder with a ``metadata.yaml`` and its storage, ``*.mcap`` (the default
since ROS 2 Iron) or ``*.db3`` (sqlite3), as ``ros2 bag record /joint_states`` writes
it; a single ``.mcap`` file is read too. :func:`~drake_fdi.logs.load_log` reads either
(``load_log(path, plant, bag=BagOptions(...))``) and returns
what it returns for a CSV log: the time, the plant's state x = [q, v] and the actuation
u, each message's joints mapped onto the plant's by name.

What a JointState says, and how it is read (:class:`BagOptions`):

- **time**: the message's ``header.stamp`` (``stamps="header"``, the robot's clock), or
  the time the recorder received it (``stamps="receive"``); t = 0 s at the first
  message. Messages repeated with the same stamp and the same values (a republished
  message) are dropped and counted; the same stamp with other values is an error.
- **joints**: by name (``name[]``), in any order, which may change between messages.
  Every 1-dof joint of the plant must be in the messages, and every name of the
  messages must be a joint of the plant; ``at_rest`` names joints the messages leave
  out (a gripper's fingers), held at their default positions with no actuation (as the
  live monitor holds the joints its status message lacks).
- **velocity**: the message's ``velocity[]``; messages without one are refused unless
  ``velocity="difference"``: the positions differenced over the stamps
  (``numpy.gradient``, second-order central differences), then a centred moving average
  over ``velocity_window`` samples.
- **effort**: the actuation u of the actuator that drives each joint. ``"torque"``:
  N m (or N), as franka_ros2 publishes the measured link torque; ``"current"``: A,
  multiplied by ``torque_constant`` (N m/A, gear ratio included, per actuator), as
  ur_robot_driver publishes motor currents without its torque interface. With
  ``command_topic``, u is that topic's effort (the latest command at or before each
  state message; state messages before the first command are dropped).

Every problem is a one-line ValueError naming the bag and what is wrong: a missing
topic (listing the bag's JointState topics), another message type, missing or unknown
joint names (listing both sides), messages without velocity or effort, a truncated or
corrupt storage.

:func:`write_bag` writes a log of a plant as such a bag (MCAP or sqlite3 storage, or a
single ``.mcap`` file), whole or not at all; ``drake-fdi convert`` is it on the command
line. Reading and writing need ``rosbags`` (``pip install "drake_fdi[ros]"``); it is
imported when a bag is read or written. The messages are decoded in batches with numpy
(the fixed layout of a topic's messages), not one Python object per message; an MCAP
bag's chunks are parsed with numpy too (a chunk's messages as the rows of one array),
other storage goes through rosbags' own iterator.
"""

from __future__ import annotations

import contextlib
import os
import shutil
import struct
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from drake_fdi._validation import check_choice

__all__ = [
    "EFFORTS",
    "JOINT_STATE",
    "STAMPS",
    "STORAGES",
    "VELOCITIES",
    "BagOptions",
    "is_bag",
    "read_bag",
    "write_bag",
    "write_joint_states",
]

#: The message type read and written.
JOINT_STATE = "sensor_msgs/msg/JointState"
#: What ``BagOptions(effort=...)`` may say the messages' effort is.
EFFORTS = ("torque", "current")
#: Which time stamps ``BagOptions(stamps=...)`` reads.
STAMPS = ("header", "receive")
#: Where ``BagOptions(velocity=...)`` takes the velocities from.
VELOCITIES = ("measured", "difference")
#: The storage formats :func:`write_bag` writes.
STORAGES = ("mcap", "sqlite3")
#: Messages decoded at a time (bounds the raw bytes held while reading).
_CHUNK = 16384
_INSTALL = 'reading and writing ROS 2 bags needs rosbags: pip install "drake_fdi[ros]"'


@dataclass(frozen=True)
class BagOptions:
    """How a bag's JointState messages are read (see the module docstring).

    Attributes:
        topic: the JointState topic of the joint states.
        command_topic: a second JointState topic whose effort is the commanded
            actuation (u), for drivers that publish it apart; None: u is ``topic``'s
            effort.
        effort: what ``effort`` holds: ``"torque"`` (N m, or N for a prismatic joint)
            or ``"current"`` (A; times ``torque_constant``).
        torque_constant: with ``effort="current"``, N m/A per actuator of the plant, in
            the plant's actuator order, gear ratio included.
        stamps: ``"header"`` (``header.stamp``) or ``"receive"`` (the recorder's time).
        velocity: ``"measured"`` (the messages' velocity; refused when they have none)
            or ``"difference"`` (the positions differenced, then averaged over
            ``velocity_window`` samples).
        velocity_window: the centred moving average's length (samples, odd, >= 1) of
            ``velocity="difference"``.
    """

    topic: str = "/joint_states"
    command_topic: str | None = None
    effort: str = "torque"
    torque_constant: tuple[float, ...] | None = None
    stamps: str = "header"
    velocity: str = "measured"
    velocity_window: int = 5

    def validate(self, num_actuators: int | None = None) -> None:
        """ValueError naming the field that is wrong.

        Args:
            num_actuators: the plant's actuator count (checks ``torque_constant``'s
                length), or None.
        """
        for name in ("topic", "command_topic"):
            value = getattr(self, name)
            if value is None and name == "command_topic":
                continue
            if not isinstance(value, str) or not value.startswith("/"):
                raise ValueError(
                    f"{name} must be a topic name such as '/joint_states', got {value!r}"
                )
        if self.command_topic == self.topic:
            raise ValueError(
                f"command_topic must be another topic than topic ({self.topic!r}), or None"
            )
        check_choice("effort", self.effort, EFFORTS)
        check_choice("stamps", self.stamps, STAMPS)
        check_choice("velocity", self.velocity, VELOCITIES)
        window = self.velocity_window
        if isinstance(window, bool) or not isinstance(window, int) or window < 1 or window % 2 == 0:
            raise ValueError(f"velocity_window must be an odd integer >= 1, got {window!r}")
        k = self.torque_constant
        if self.effort == "torque":
            if k is not None:
                raise ValueError(
                    "torque_constant is for effort='current' (A -> N m); with effort='torque' "
                    f"give None, got {k!r}"
                )
            return
        if k is None:
            raise ValueError(
                "torque_constant: effort='current' needs the torque constant (N m/A, gear "
                "ratio included) of every actuator"
            )
        try:
            values = [float(c) for c in k]
        except (TypeError, ValueError):
            raise ValueError(f"torque_constant must be numbers (N m/A), got {k!r}") from None
        if not all(np.isfinite(values)) or not all(c != 0 for c in values):
            raise ValueError(f"torque_constant must be finite and non-zero (N m/A), got {k!r}")
        if num_actuators is not None and len(values) != num_actuators:
            raise ValueError(
                f"torque_constant must have one value per actuator of the plant "
                f"({num_actuators}), got {len(values)}"
            )


def is_bag(path) -> bool:
    """Whether ``path`` names a bag: a folder with a ``metadata.yaml``, or a ``.mcap`` or
    ``.db3`` file.

    Args:
        path: a path (str or os.PathLike).
    """
    path = Path(path)
    if path.is_dir():
        return (path / "metadata.yaml").is_file()
    return path.suffix.lower() in (".mcap", ".db3")


def _rosbags():
    """The rosbags modules this one uses; ValueError (one line) without rosbags."""
    try:
        from rosbags.rosbag2 import Reader, StoragePlugin, Writer
        from rosbags.typesys import Stores, get_typestore
    except ImportError:
        raise ValueError(_INSTALL) from None
    return Reader, Writer, StoragePlugin, get_typestore(Stores.ROS2_HUMBLE)


# --- CDR: the bytes of a JointState -------------------------------------------------------


@dataclass(frozen=True)
class _Layout:
    """Where the fields of a JointState's CDR bytes are (offsets from the buffer's
    start, the 4-byte encapsulation header included)."""

    size: int
    little: bool
    names: tuple[str, ...]
    position: tuple[int, int]  # (offset of the first double, count)
    velocity: tuple[int, int]
    effort: tuple[int, int]


def _parse(data) -> tuple[_Layout, int, int]:
    """(layout, sec, nanosec) of one serialized JointState; ValueError if malformed."""
    data = bytes(data)
    if len(data) < 4 or data[0] != 0 or data[1] not in (0, 1):
        raise ValueError("not CDR data (its encapsulation header)")
    little = data[1] == 1
    e = "<" if little else ">"
    pos = 4

    def align(n):
        nonlocal pos
        pos += (-(pos - 4)) % n

    def u32():
        nonlocal pos
        align(4)
        (value,) = struct.unpack_from(e + "I", data, pos)
        pos += 4
        return value

    def string():
        nonlocal pos
        n = u32()
        if n == 0 or pos + n > len(data):
            raise ValueError("a string runs past the message's end")
        text = data[pos : pos + n - 1].decode("utf-8")
        pos += n
        return text

    def doubles():
        nonlocal pos
        n = u32()
        if n:
            align(8)
        start = pos
        pos += 8 * n
        if pos > len(data):
            raise ValueError("an array runs past the message's end")
        return start, n

    try:
        sec, nanosec = struct.unpack_from(e + "iI", data, 4)
        pos = 12
        string()  # header.frame_id
        names = tuple(string() for _ in range(u32()))
        position, velocity, effort = doubles(), doubles(), doubles()
    except (struct.error, UnicodeDecodeError, MemoryError) as error:
        raise ValueError(f"not a JointState ({error})") from None
    layout = _Layout(len(data), little, names, position, velocity, effort)
    return layout, sec, nanosec


def _template(names, counts, *, frame_id: str = "") -> tuple[bytes, _Layout]:
    """The CDR bytes of a JointState with these names and array lengths (stamp and values
    zero) and their layout: what :func:`write_joint_states` fills in."""
    out = bytearray(b"\x00\x01\x00\x00") + bytearray(8)

    def align(n):
        out.extend(b"\x00" * ((-(len(out) - 4)) % n))

    def u32(value):
        align(4)
        out.extend(struct.pack("<I", value))

    def string(text):
        raw = text.encode("utf-8") + b"\x00"
        u32(len(raw))
        out.extend(raw)

    string(frame_id)
    u32(len(names))
    for name in names:
        string(name)
    fields = []
    for n in counts:
        u32(n)
        if n:
            align(8)
        fields.append((len(out), n))
        out.extend(bytes(8 * n))
    layout = _Layout(len(out), True, tuple(names), *fields)
    return bytes(out), layout


def _values_mask(layout: _Layout) -> np.ndarray:
    """The bytes of a layout that are not the stamp or the doubles (equal in every
    message of the layout)."""
    mask = np.ones(layout.size, dtype=bool)
    mask[4:12] = False
    for start, n in (layout.position, layout.velocity, layout.effort):
        mask[start : start + 8 * n] = False
    return mask


# --- reading ------------------------------------------------------------------------------


class _Columns:
    """A topic's samples, in growing numpy arrays (message number, stamps, and position,
    velocity and effort in the order of ``joints``); NaN where a message has no value."""

    def __init__(self, joints, capacity: int):
        self.joints = list(joints)
        self.n = 0
        capacity = max(int(capacity), 1024)
        k = len(self.joints)
        self.index = np.empty(capacity, dtype=np.int64)
        self.header = np.empty(capacity, dtype=np.int64)
        self.receive = np.empty(capacity, dtype=np.int64)
        self.values = {f: np.empty((capacity, k)) for f in ("position", "velocity", "effort")}
        self.lacks: dict[str, int] = {}  # field -> the first message without it

    def _room(self, m: int) -> None:
        need = self.n + m
        if need <= len(self.index):
            return
        capacity = max(need, int(1.5 * len(self.index)))
        for name in ("index", "header", "receive"):
            old = getattr(self, name)
            new = np.empty(capacity, dtype=old.dtype)
            new[: self.n] = old[: self.n]
            setattr(self, name, new)
        for field, old in self.values.items():
            new = np.empty((capacity, old.shape[1]))
            new[: self.n] = old[: self.n]
            self.values[field] = new

    def add(self, first: int, header, receive, values: dict) -> None:
        m = len(header)
        self._room(m)
        rows = slice(self.n, self.n + m)
        self.index[rows] = np.arange(first, first + m)
        self.header[rows] = header
        self.receive[rows] = receive
        for field, array in self.values.items():
            array[rows] = values[field]
        self.n += m

    def trimmed(self):
        n = self.n
        return (
            self.index[:n],
            self.header[:n],
            self.receive[:n],
            {f: a[:n] for f, a in self.values.items()},
        )


class _Decoder:
    """Decodes a topic's raw messages into :class:`_Columns`, a chunk at a time."""

    def __init__(self, where, topic, plant_joints, at_rest, capacity, *, ignored=()):
        self.where, self.topic = where, topic
        self.plant_joints = list(plant_joints)  # the names, in the plant's order
        self.at_rest = set(at_rest)
        self.ignored = set(ignored)  # plant joints the messages may name, not read
        self.wanted = [
            j for j in self.plant_joints if j not in self.at_rest and j not in self.ignored
        ]
        self.columns = _Columns(self.wanted, capacity)
        self.maps: dict[tuple[str, ...], np.ndarray] = {}
        self.layout: _Layout | None = None
        self.mask = None
        self.reference = None
        self.count = 0
        self.first_names: tuple[str, ...] | None = None  # the first message's

    def joint_map(self, names: tuple[str, ...], message: int) -> np.ndarray:
        """The index in ``names`` of each wanted plant joint; ValueError for names that
        do not match the plant's."""
        found = self.maps.get(names)
        if found is not None:
            return found
        where = f"{self.where}: {self.topic} message {message}"
        repeated = sorted({n for n in names if names.count(n) > 1})
        if repeated:
            raise ValueError(f"{where} names the joints {repeated} more than once: {list(names)}")
        plant = set(self.plant_joints)
        unknown = [n for n in names if n not in plant]
        missing = [j for j in self.wanted if j not in names]
        # a joint without an actuator in a command topic's messages is not read
        resting = [n for n in names if n in self.at_rest]
        if resting:
            raise ValueError(
                f"at_rest: joint(s) {resting} are in {self.where} ({self.topic} names them)"
            )
        if unknown or missing:
            parts = []
            if unknown:
                parts.append(f"not joints of the plant: {unknown}")
            if missing:
                parts.append(f"the plant's joints not in the message: {missing}")
            raise ValueError(
                f"{where}: its joint names do not match the plant's ({'; '.join(parts)}); the "
                f"message names {list(names)}, the plant's 1-dof joints are "
                f"{self.plant_joints}"
                + (
                    "; a joint the messages leave out may be held at rest (at_rest, "
                    "--at-rest JOINT)"
                    if missing
                    else ""
                )
            )
        found = np.array([names.index(j) for j in self.wanted], dtype=np.intp)
        self.maps[names] = found
        return found

    def decode(self, raws: list, receive) -> None:
        """Adds a batch of raw messages (with their receive times, ns)."""
        size = len(raws[0])
        if all(len(r) == size for r in raws):
            self.decode_rows(
                np.frombuffer(b"".join(raws), dtype=np.uint8).reshape(-1, size), receive
            )
            return
        first = self.count
        self.count += len(raws)
        for k, raw in enumerate(raws):  # messages of several sizes: one at a time
            self._one(raw, receive[k], first + k)

    def decode_rows(self, rows: np.ndarray, receive) -> None:
        """Adds a batch of raw messages of one size, a row each (uint8, (m, size))."""
        first = self.count
        self.count += len(rows)
        for attempt in range(2):
            if attempt or self.layout is None or rows.shape[1] != self.layout.size:
                self._new_layout(rows[0].tobytes(), first)
            if rows.shape[1] != self.layout.size:
                break
            if (rows[:, self.mask] == self.reference).all():
                self._fast(rows, receive, first)
                return
        for k, row in enumerate(rows):  # layouts mixed in the batch: one at a time
            self._one(row.tobytes(), receive[k], first + k)

    def _new_layout(self, raw, message: int) -> None:
        try:
            layout, _, _ = _parse(raw)
        except ValueError as e:
            raise ValueError(f"{self.where}: {self.topic} message {message} is {e}") from None
        self._check_counts(layout, message)
        self.joint_map(layout.names, message)
        if self.first_names is None:
            self.first_names = layout.names
        self.layout = layout
        self.mask = _values_mask(layout)
        self.reference = np.frombuffer(bytes(raw), dtype=np.uint8)[self.mask]

    def _check_counts(self, layout: _Layout, message: int) -> None:
        n = len(layout.names)
        for field in ("position", "velocity", "effort"):
            count = getattr(layout, field)[1]
            if count == 0:
                self.columns.lacks.setdefault(field, message)
            elif count != n:
                raise ValueError(
                    f"{self.where}: {self.topic} message {message} has {count} {field} values "
                    f"for its {n} joint names (a JointState's arrays are as long as name[], "
                    "or empty)"
                )

    def _values(self, layout, doubles, m: int, message: int) -> dict:
        """{field: (m, k) values in the wanted order} of ``m`` decoded messages;
        ``doubles(start, count)`` gives a field's (m, count) array (NaN: no values)."""
        columns = self.joint_map(layout.names, message)
        out = {}
        for field in ("position", "velocity", "effort"):
            start, count = getattr(layout, field)
            if count:
                out[field] = doubles(start, count)[:, columns]
            else:
                out[field] = np.full((m, len(columns)), np.nan)
        return out

    def _fast(self, buffer: np.ndarray, receive, first: int) -> None:
        layout = self.layout
        e = "<" if layout.little else ">"

        def doubles(start, count):
            raw = np.ascontiguousarray(buffer[:, start : start + 8 * count])
            return raw.view(e + "f8").reshape(len(buffer), count)

        stamp = np.ascontiguousarray(buffer[:, 4:12])
        sec = stamp[:, :4].copy().view(e + "i4").ravel().astype(np.int64)
        nanosec = stamp[:, 4:].copy().view(e + "u4").ravel().astype(np.int64)
        header = sec * 1_000_000_000 + nanosec
        values = self._values(layout, doubles, len(buffer), first)
        self.columns.add(first, header, receive, values)

    def _one(self, raw, receive: int, message: int) -> None:
        try:
            layout, sec, nanosec = _parse(raw)
        except ValueError as e:
            raise ValueError(f"{self.where}: {self.topic} message {message} is {e}") from None
        self._check_counts(layout, message)
        data = bytes(raw)
        e = "<" if layout.little else ">"

        def doubles(start, count):
            return np.frombuffer(data, dtype=e + "f8", count=count, offset=start)[None, :]

        header = np.array([sec * 1_000_000_000 + nanosec], dtype=np.int64)
        values = self._values(layout, doubles, 1, message)
        self.columns.add(message, header, [receive], values)


def _messages(reader, connections, where: str):
    """The reader's (connection, receive time, raw) tuples; its storage's failures as one
    line naming the bag."""
    iterator = iter(reader.messages(connections=connections))
    while True:
        try:
            item = next(iterator)
        except StopIteration:
            return
        except Exception as e:  # rosbags, zstd, lz4 and sqlite raise many kinds
            raise ValueError(
                f"{where} cannot be read to its end (truncated or corrupt?): "
                f"{type(e).__name__}: {' '.join(str(e).split())}"
            ) from None
        yield item


def _mcap_storages(reader):
    """The MCAP files of an open rosbags Reader when every one is chunked, its chunks in
    time order without overlaps (what ``ros2 bag record`` and :func:`write_bag` write);
    None otherwise (read through rosbags' own iterator)."""
    try:
        from rosbags.rosbag2.storage_mcap import McapReader
    except ImportError:  # pragma: no cover - another rosbags layout
        return None
    storage = reader.storage
    storages = getattr(storage, "storages", [storage])
    metadata = getattr(storage, "metadata", None)
    if getattr(metadata, "compression_mode", None) == "message":
        return None
    for one in storages:
        if not isinstance(one, McapReader) or not getattr(one, "chunks", None):
            return None  # another storage, or rosbags' reader laid out otherwise
        if getattr(one, "bio", None) is None or not hasattr(one, "connections"):
            return None
        chunks = sorted(one.chunks, key=lambda c: c.message_start_time)
        if any(
            b.message_start_time < a.message_end_time
            for a, b in zip(chunks, chunks[1:], strict=False)
        ):
            return None
    return storages


def _mcap_blocks(reader, topics: set, where: str):
    """(topic, receive times, rows of raw messages) of each MCAP chunk, in the order
    rosbags reads them, or None when the bag is not chunked MCAP (:func:`_mcap_storages`)."""
    storages = _mcap_storages(reader)
    if storages is None:
        return None
    return _chunk_blocks(storages, topics, where)


def _chunk_blocks(storages, topics, where):
    from rosbags.rosbag2.storage_mcap import decompress

    for storage in storages:
        channels = {c.id: c.topic for c in storage.connections if c.topic in topics}
        for chunk in sorted(storage.chunks, key=lambda c: c.message_start_time):
            if not any(chunk.channel_count.get(c, 0) for c in channels):
                continue
            try:  # the chunk record: 9 bytes of op and length, then its fields
                bio = storage.bio
                bio.seek(chunk.chunk_start_offset + 9 + 24)
                crc = int.from_bytes(bio.read(4), "little")
                bio.seek(chunk.chunk_start_offset + 9 + 40 + len(chunk.compression))
                data = bio.read(chunk.compressed_size)
                if len(data) != chunk.compressed_size:
                    raise EOFError(f"a chunk at byte {chunk.chunk_start_offset} is cut off")
                raw = decompress(data, chunk.compression, chunk.uncompressed_size, crc)
            except Exception as e:
                raise ValueError(
                    f"{where} cannot be read to its end (truncated or corrupt?): "
                    f"{type(e).__name__}: {' '.join(str(e).split())}"
                ) from None
            yield from _chunk_messages(raw, channels, where)


def _chunk_messages(raw: bytes, channels: dict, where: str):
    """(topic, receive times, rows) of a decompressed chunk's message records (op 0x05:
    channel u16, sequence u32, log time u64, publish time u64, data), by log time."""
    buffer = np.frombuffer(raw, dtype=np.uint8)
    size = len(raw)
    stride = 9 + int.from_bytes(raw[1:9], "little") if size >= 9 else 0
    if raw[:1] == b"\x05" and stride > 31 and size % stride == 0:
        records = buffer.reshape(-1, stride)
        if (records[:, 0] == 5).all() and (records[:, 1:9] == records[0, 1:9]).all():
            channel = records[:, 9:11].copy().view("<u2").ravel()
            log_time = records[:, 15:23].copy().view("<u8").ravel().astype(np.int64)
            for cid, topic in channels.items():
                mine = channel == cid
                if not mine.any():
                    continue
                times, rows = log_time[mine], records[mine, 31:]
                if np.any(np.diff(times) < 0):
                    order = np.argsort(times, kind="stable")
                    times, rows = times[order], rows[order]
                yield topic, times, rows
            return
    found: dict = {}  # records of several sizes or kinds: walk them
    at = 0
    while at + 9 <= size:
        op, length = raw[at], int.from_bytes(raw[at + 1 : at + 9], "little")
        if at + 9 + length > size:
            raise ValueError(f"{where}: a record of an MCAP chunk runs past its end (corrupt?)")
        if op == 0x05 and length >= 22:
            cid = int.from_bytes(raw[at + 9 : at + 11], "little")
            if cid in channels:
                stamp = int.from_bytes(raw[at + 15 : at + 23], "little")
                found.setdefault(cid, []).append((stamp, raw[at + 31 : at + 9 + length]))
        at += 9 + length
    for cid, messages in found.items():
        messages.sort(key=lambda m: m[0])
        times = np.array([m[0] for m in messages], dtype=np.int64)
        sizes = {len(m[1]) for m in messages}
        if len(sizes) == 1:
            rows = np.frombuffer(b"".join(m[1] for m in messages), dtype=np.uint8)
            yield channels[cid], times, rows.reshape(len(messages), -1)
        else:
            for stamp, data in messages:
                yield channels[cid], np.array([stamp]), np.frombuffer(data, np.uint8)[None, :]


def _open(path: Path, where: str, stack: contextlib.ExitStack):
    """The bag's open rosbags Reader (closed by ``stack``); one line for what fails."""
    Reader, _, _, _ = _rosbags()
    try:
        return stack.enter_context(Reader(path))
    except Exception as e:  # a missing metadata.yaml, a broken header or summary, ...
        raise ValueError(
            f"{where} cannot be opened as a rosbag2 (truncated or corrupt?): "
            f"{type(e).__name__}: {' '.join(str(e).split())}"
        ) from None


def _topic(reader, topic: str, where: str, flag: str):
    """The connections of ``topic``; ValueError listing the JointState topics otherwise."""
    connections = [c for c in reader.connections if c.topic == topic]
    joint_topics = sorted({c.topic for c in reader.connections if c.msgtype == JOINT_STATE})
    if not connections:
        others = sorted({c.topic for c in reader.connections})
        raise ValueError(
            f"{where} has no topic {topic!r} ({flag}); its {JOINT_STATE} topics: "
            f"{joint_topics or 'none'}" + (f" (all its topics: {others})" if others else "")
        )
    types = sorted({c.msgtype for c in connections})
    if types != [JOINT_STATE]:
        raise ValueError(
            f"{where}: topic {topic!r} holds {', '.join(types)} messages, not {JOINT_STATE}; "
            f"its {JOINT_STATE} topics: {joint_topics or 'none'}"
        )
    return connections


def read_bag(path, plant, *, options: BagOptions | None = None, at_rest=()):
    """(t, x, u, info) of a bag's JointState messages for ``plant``, as
    :func:`~drake_fdi.logs.load_log` returns them (which checks the time stamps after).

    Args:
        path: a rosbag2 folder (with ``metadata.yaml``) or a ``.mcap`` / ``.db3`` file.
        plant: the finalized MultibodyPlant the bag is of.
        options: how to read it (:class:`BagOptions`; None: the defaults).
        at_rest: joints that the messages leave out, held at rest at their default
            positions with no actuation (as the live monitor does).

    Returns:
        t (N,) s from the first message, x = [q, v], u, and ``info`` as
        :func:`~drake_fdi.logs.load_log`'s with also ``"mapping"``: the lines that say
        every decision (topic, stamps, joints, velocity, effort, dropped messages),
        ``"lines"``: the message number of each sample, and ``"stamp0"``: the first
        stamp (ns).

    Raises:
        ValueError: see the module docstring — naming the bag and what is wrong.
    """
    from drake_fdi._plant import actuator_joint_names
    from drake_fdi.logs import _csv_joints

    options = BagOptions() if options is None else options
    if not isinstance(options, BagOptions):
        raise TypeError(f"options must be a BagOptions, got {options!r}")
    options.validate(plant.num_actuators())
    path = Path(path)
    where = f"bag {str(path)!r}"
    if not path.exists():
        raise ValueError(f"{where} does not exist")
    if path.is_dir() and not (path / "metadata.yaml").is_file():
        raise ValueError(
            f"{where} is a folder without metadata.yaml (a rosbag2 folder has one; "
            "`ros2 bag reindex` writes it for a recording that was cut off)"
        )
    joints = _csv_joints(plant, where)
    for joint in at_rest:
        if joint not in joints:
            raise ValueError(
                f"at_rest: no 1-dof joint {joint!r} in the plant; joints: {sorted(joints)}"
            )
    actuated = actuator_joint_names(plant)  # an actuated joint at rest: no actuation
    with contextlib.ExitStack() as stack:
        reader = _open(path, where, stack)
        state = _topic(reader, options.topic, where, "topic, --topic")
        command = (
            None
            if options.command_topic is None
            else _topic(reader, options.command_topic, where, "command_topic, --command-topic")
        )
        decoders = {
            options.topic: _Decoder(
                where, options.topic, joints, at_rest, sum(c.msgcount for c in state)
            )
        }
        if command is not None:
            decoders[options.command_topic] = _Decoder(
                where,
                options.command_topic,
                joints,
                (),
                sum(c.msgcount for c in command),
                ignored=[j for j in joints if j not in actuated or j in at_rest],
            )
        blocks = _mcap_blocks(reader, set(decoders), where)
        if blocks is not None:  # MCAP chunks, parsed with numpy
            for topic, receive, rows in blocks:
                decoders[topic].decode_rows(rows, receive)
        pending = {topic: ([], []) for topic in decoders}
        generic = [] if blocks is not None else _messages(reader, state + (command or []), where)
        for connection, receive, raw in generic:
            raws, times = pending[connection.topic]
            raws.append(raw)
            times.append(receive)
            if len(raws) == _CHUNK:
                decoders[connection.topic].decode(raws, times)
                raws.clear()
                times.clear()
        for topic, (raws, times) in pending.items():
            if raws:
                decoders[topic].decode(raws, times)
        counted = {c.topic: 0 for c in state + (command or [])}
        for c in state + (command or []):
            counted[c.topic] += c.msgcount
    for topic, decoder in decoders.items():
        if decoder.count < counted[topic]:
            raise ValueError(
                f"{where} is truncated: its index says {counted[topic]} messages on {topic}, "
                f"its storage holds {decoder.count}"
            )
        if decoder.count == 0:
            raise ValueError(f"{where}: topic {topic!r} has no messages")
    return _assemble(where, plant, joints, actuated, options, decoders, at_rest)


def _stamps(columns: _Columns, options: BagOptions) -> np.ndarray:
    return columns.header if options.stamps == "header" else columns.receive


def _seconds(ns) -> str:
    """A stamp in ns as exact seconds (``1750000000.000000001``)."""
    sec, nanosec = divmod(int(ns), 1_000_000_000)
    return f"{sec}.{nanosec:09d}"


def _drop_repeats(where, topic, index, stamps, values):
    """The samples without messages repeated (same stamp, same values); ValueError for a
    stamp repeated with other values."""
    same = np.flatnonzero(np.diff(stamps) == 0) + 1
    if not len(same):
        return index, stamps, values, 0
    for k in same:
        for array in values.values():
            a, b = array[k], array[k - 1]
            if not np.array_equal(a, b, equal_nan=True):
                raise ValueError(
                    f"{where}: {topic} messages {index[k - 1]} and {index[k]} have the same "
                    f"stamp ({_seconds(stamps[k])} s) and different values: which did the "
                    "robot measure?"
                )
    keep = np.ones(len(stamps), dtype=bool)
    keep[same] = False
    return index[keep], stamps[keep], {f: a[keep] for f, a in values.items()}, len(same)


def _difference(t: np.ndarray, q: np.ndarray, window: int) -> np.ndarray:
    """Velocities from positions: numpy.gradient over t, then a centred moving average of
    ``window`` samples (shorter at the ends)."""
    v = np.gradient(q, t, axis=0, edge_order=2) if len(t) > 2 else np.gradient(q, t, axis=0)
    if window == 1:
        return v
    half = window // 2
    c = np.vstack([np.zeros((1, v.shape[1])), np.cumsum(v, axis=0)])
    n = len(v)
    lo = np.clip(np.arange(n) - half, 0, n)
    hi = np.clip(np.arange(n) + half + 1, 0, n)
    return (c[hi] - c[lo]) / (hi - lo)[:, None]


def _assemble(where, plant, joints, actuated, options, decoders, at_rest):
    decoder = decoders[options.topic]
    topic = options.topic
    index, _, _, values = decoder.columns.trimmed()
    stamps = _stamps(decoder.columns, options)[: decoder.columns.n]
    index, stamps, values, repeated = _drop_repeats(where, topic, index, stamps, values)
    lacks = decoder.columns.lacks
    use_command = options.command_topic is not None
    if "position" in lacks:
        raise ValueError(f"{where}: {topic} message {lacks['position']} has no position")
    if "effort" in lacks and not use_command:
        raise ValueError(
            f"{where}: {topic} message {lacks['effort']} has no effort: the actuation u is "
            "read from it (or give command_topic, --command-topic, a topic whose effort is "
            "the command)"
        )
    if "velocity" in lacks and options.velocity == "measured":
        raise ValueError(
            f"{where}: {topic} message {lacks['velocity']} has no velocity; to difference the "
            "positions instead, give velocity='difference' (--velocity-from-positions)"
        )
    origin = int(stamps[0])
    t = (stamps - origin) / 1e9
    mapping = [
        f"topic {topic} ({JOINT_STATE}, {len(index) + repeated} messages); "
        + (
            "time: header.stamp"
            if options.stamps == "header"
            else "time: the recorder's receive time (not header.stamp)"
        )
        + f", t = 0 s at the first message ({_seconds(origin)} s)"
    ]
    if repeated:
        mapping.append(f"dropped {repeated} repeated messages (the same stamp and values)")
    wanted = decoder.wanted
    mapping.append(
        f"joints by name: the messages' {', '.join(decoder.first_names)} -> the plant's "
        + ", ".join(wanted)
        + (
            f"; held at rest at their default positions, no actuation (not in the messages): "
            f"{', '.join(at_rest)}"
            if at_rest
            else ""
        )
        + ("; the joints' order changes between messages" if len(decoder.maps) > 1 else "")
    )
    q = values["position"]
    if options.velocity == "difference":
        v = _difference(t, q, options.velocity_window)
        mapping.append(
            "velocity: differenced from the positions (numpy.gradient over the stamps, then "
            f"a centred moving average of {options.velocity_window} samples)"
            + ("; the messages' own velocities are not used" if "velocity" not in lacks else "")
        )
    else:
        v = values["velocity"]
        mapping.append("velocity: the messages' velocity")
    arrays = [f"{topic}.position", f"{topic}.velocity" if options.velocity == "measured" else ""]
    if use_command:
        effort, dropped = _commands(where, options, decoders[options.command_topic], stamps)
        keep = slice(dropped, None)
        if dropped:
            mapping.append(
                f"dropped the first {dropped} {topic} messages: before the first "
                f"{options.command_topic} message"
            )
            if len(stamps) - dropped < 2:
                raise ValueError(
                    f"{where}: {options.command_topic}'s first command comes after all but "
                    f"{len(stamps) - dropped} of the {topic} messages"
                )
            t = (stamps[keep] - stamps[dropped]) / 1e9
            index, q, v = index[keep], q[keep], v[keep]
        source = f"{options.command_topic}'s effort (the latest command at or before each state)"
        arrays.append(f"{options.command_topic}.effort")
    else:
        effort = values["effort"]
        source = f"{topic}'s effort"
        arrays.append(f"{topic}.effort")
    column = {j: c for c, j in enumerate(wanted)}
    u = np.empty((len(t), plant.num_actuators()))
    for a, joint in enumerate(actuated):
        u[:, a] = 0.0 if joint in at_rest else effort[:, column[joint]]
    if options.effort == "current":
        k = np.asarray(options.torque_constant, dtype=float)
        u *= k
        gains = ", ".join(f"{j} {c:g}" for j, c in zip(actuated, k, strict=True))
        mapping.append(
            f"effort: motor current (A) from {source}, times the torque constants "
            f"(N m/A, gear included) {gains} = u"
        )
    else:
        mapping.append(
            f"effort: joint torque (N m) from {source} = u of the actuator of each joint"
        )
    nq = plant.num_positions()
    x = np.zeros((len(t), nq + plant.num_velocities()))
    for name, joint in joints.items():
        if name in at_rest:
            x[:, joint.position_start()] = joint.default_positions()[0]
            continue
        x[:, joint.position_start()] = q[:, column[name]]
        x[:, nq + joint.velocity_start()] = v[:, column[name]]
    description = f"the JointState messages of {topic}" + (
        f" with the effort of {options.command_topic}" if use_command else ""
    )
    info = {
        "signals": "recorded",
        "arrays": [a for a in arrays if a],
        "description": description,
        "at_rest": list(at_rest),
        "mapping": mapping,
        "lines": index,
        "stamp0": int(stamps[0]),
    }
    return t, x, u, info


def _commands(where, options, decoder: _Decoder, stamps):
    """(effort at each state stamp from the command topic, the state samples before the
    first command)."""
    index, _, _, values = decoder.columns.trimmed()
    command = _stamps(decoder.columns, options)[: decoder.columns.n]
    if "effort" in decoder.columns.lacks:
        raise ValueError(
            f"{where}: {options.command_topic} message {decoder.columns.lacks['effort']} has no "
            "effort (the command)"
        )
    order = np.argsort(command, kind="stable")
    command, effort = command[order], values["effort"][order]
    at = np.searchsorted(command, stamps, side="right") - 1
    dropped = int(np.count_nonzero(at < 0))
    if dropped == len(stamps):
        raise ValueError(
            f"{where}: every {options.topic} message comes before the first "
            f"{options.command_topic} message"
        )
    return effort[at[dropped:]], dropped


# --- writing ------------------------------------------------------------------------------


def write_joint_states(
    path,
    time,
    names,
    position,
    velocity=None,
    effort=None,
    *,
    storage: str = "mcap",
    topic: str = "/joint_states",
    command=None,
    command_topic: str = "/joint_commands",
    start_ns: int = 0,
) -> Path:
    """Writes JointState messages into a new bag, whole or not at all.

    Args:
        path: the bag to create: a folder (rosbag2 with ``metadata.yaml``), or a file
            ending in ``.mcap`` (a single MCAP file). It must not exist.
        time: (N,) s, increasing; the header stamps (and receive times) are
            ``start_ns`` + ``time`` in ns.
        names: the n joint names of every message.
        position: (N, n).
        velocity: (N, n), or None: messages without velocity.
        effort: (N, n), or None: messages without effort.
        storage: ``"mcap"`` or ``"sqlite3"`` (a folder only).
        topic: the topic of the messages.
        command: (N, n) efforts written as a second topic ``command_topic`` (the same
            stamps, empty position and velocity), or None.
        command_topic: the topic of ``command``.
        start_ns: the stamp (ns since 1970) of time 0.

    Returns:
        The bag's path.

    Raises:
        ValueError: an existing ``path``, an unknown storage, arrays of the wrong shape,
            or a failed write (nothing is left behind).
    """
    _, Writer, StoragePlugin, typestore = _rosbags()
    storage = check_choice("storage", storage, STORAGES)
    path = Path(path)
    single = path.suffix.lower() == ".mcap"
    if single and storage != "mcap":
        raise ValueError(f"storage={storage!r}: a single file {str(path)!r} is MCAP; give a folder")
    if path.exists() or path.is_symlink():
        raise ValueError(f"{str(path)!r} exists: a bag is written to a new path")
    if not path.parent.is_dir():
        raise ValueError(f"{str(path.parent)!r} is not a folder (the bag's parent)")
    names = [str(n) for n in names]
    t = np.asarray(time, dtype=float)
    n = len(names)
    arrays = {"position": position, "velocity": velocity, "effort": effort, "command": command}
    for key, value in arrays.items():
        if value is None:
            continue
        value = np.asarray(value, dtype=float)
        if value.shape != (len(t), n):
            raise ValueError(f"{key} must have shape ({len(t)}, {n}), got {value.shape}")
        arrays[key] = value
    if arrays["position"] is None:
        raise ValueError("position: a JointState bag needs the positions")
    if t.ndim != 1 or not np.all(np.isfinite(t)) or np.any(np.diff(t) <= 0):
        raise ValueError("time must be finite and increasing (N,) seconds")
    stamps = int(start_ns) + np.round(t * 1e9).astype(np.int64)
    if len(stamps) and stamps[0] < 0:
        raise ValueError(
            f"time: the stamps must be >= 0 ns since 1970; give start_ns >= {-stamps[0]}"
        )
    temporary = Path(tempfile.mkdtemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent))
    bag = temporary / path.name  # its storage file is named after it, as ros2 bag does
    plugin = StoragePlugin.MCAP if storage == "mcap" else StoragePlugin.SQLITE3
    try:
        with Writer(bag, version=8, storage_plugin=plugin) as writer:
            state = writer.add_connection(topic, JOINT_STATE, typestore=typestore)
            fields = [arrays[f] for f in ("position", "velocity", "effort")]
            _write_messages(writer, state, names, stamps, fields)
            if arrays["command"] is not None:
                cmd = writer.add_connection(command_topic, JOINT_STATE, typestore=typestore)
                _write_messages(writer, cmd, names, stamps, [None, None, arrays["command"]])
        if single:
            (storage_file,) = bag.glob("*.mcap")
            os.replace(storage_file, path)
        else:
            os.replace(bag, path)
    except OSError as e:
        raise ValueError(f"cannot write the bag {str(path)!r}: {e.strerror or e}") from None
    finally:
        shutil.rmtree(temporary, ignore_errors=True)
    return path


def _write_messages(writer, connection, names, stamps, fields) -> None:
    counts = [0 if f is None else len(names) for f in fields]
    template, layout = _template(names, counts)
    base = np.frombuffer(template, dtype=np.uint8)
    starts = [layout.position[0], layout.velocity[0], layout.effort[0]]
    write = writer.write
    for first in range(0, len(stamps), _CHUNK):
        rows = slice(first, min(first + _CHUNK, len(stamps)))
        block = stamps[rows]
        buffer = np.tile(base, (len(block), 1))
        sec, nanosec = np.divmod(block, 1_000_000_000)
        buffer[:, 4:8] = sec.astype("<i4").view(np.uint8).reshape(-1, 4)
        buffer[:, 8:12] = nanosec.astype("<u4").view(np.uint8).reshape(-1, 4)
        for start, field in zip(starts, fields, strict=True):
            if field is not None:
                raw = np.ascontiguousarray(field[rows], dtype="<f8").view(np.uint8)
                buffer[:, start : start + raw.shape[1]] = raw
        for k, stamp in enumerate(block.tolist()):
            write(connection, stamp, buffer[k].tobytes())


def write_bag(
    path,
    t,
    x,
    u,
    plant,
    *,
    storage: str = "mcap",
    topic: str = "/joint_states",
    joint_order=None,
    velocity: bool = True,
    start_ns: int = 0,
) -> Path:
    """Writes a log of ``plant`` (as :func:`~drake_fdi.logs.load_log` returns it) as a
    bag of JointState messages: every 1-dof joint's position and velocity, and as effort
    the actuation u of its actuator (0 for a joint without one).

    Args:
        path: the new bag (a folder, or a ``.mcap`` file); see :func:`write_joint_states`.
        t: (N,) s.
        x: (N, nq + nv) = [q, v].
        u: (N, nu).
        plant: the finalized MultibodyPlant of the log.
        storage: ``"mcap"`` or ``"sqlite3"``.
        topic: the messages' topic.
        joint_order: the joints' names in the messages' order (the plant's 1-dof
            joints, or some of them: the others are left out, as a log's joints taken at
            rest), or None: every one, in the plant's order.
        velocity: False writes messages without velocity.
        start_ns: the stamp (ns since 1970) of t = 0.

    Returns:
        The bag's path.

    Raises:
        ValueError: as :func:`write_joint_states`, or a ``joint_order`` that is not the
            plant's joints.
    """
    from drake_fdi._plant import actuator_joint_names
    from drake_fdi.logs import _csv_joints

    joints = _csv_joints(plant, f"bag {str(path)!r}")
    order = list(joints) if joint_order is None else [str(j) for j in joint_order]
    if not order or len(set(order)) != len(order) or not set(order) <= set(joints):
        raise ValueError(
            f"joint_order must name some of the plant's 1-dof joints {list(joints)}, each "
            f"once, got {order}"
        )
    x, u = np.asarray(x, dtype=float), np.asarray(u, dtype=float)
    nq = plant.num_positions()
    q = np.column_stack([x[:, joints[j].position_start()] for j in order])
    v = np.column_stack([x[:, nq + joints[j].velocity_start()] for j in order])
    actuated = {j: a for a, j in enumerate(actuator_joint_names(plant))}
    effort = np.column_stack(
        [u[:, actuated[j]] if j in actuated else np.zeros(len(u)) for j in order]
    )
    return write_joint_states(
        path,
        t,
        order,
        q,
        v if velocity else None,
        effort,
        storage=storage,
        topic=topic,
        start_ns=start_ns,
    )
