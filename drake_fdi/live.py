"""The monitor on a running robot: its LCM status stream, as it comes.

:class:`LiveMonitor` subscribes to a robot's status channel (``lcmt_panda_status``,
``lcmt_iiwa_status``: :mod:`drake_fdi.lcm_messages`), turns each message into a sample
(t from ``utime``, the message's joints mapped to the plant's), runs
:class:`~drake_fdi.kernel.MonitorKernel` — the computation of ``drake-fdi analyze``,
built by :func:`~drake_fdi.offline.monitor_of_log` from the same arguments — and says
what it concludes: each change of verdict (one line), the verdict as a Drake
``lcmt_drake_signal`` at a stated rate, and a record (the samples as a log that
``drake-fdi analyze`` reads, the verdict history, the diagnosis).

It is a subscriber and never holds the robot up: the LCM handler only queues the
message's bytes (with its receipt time); :meth:`LiveMonitor.process` decodes what is
queued in one numpy pass and feeds it to the kernel in one batch. Messages are
processed as soon as none are pending, so a batch holds what arrived while the previous
one was computed — one sample when the monitor keeps up easily, more when messages come
faster (on the Panda a kernel call costs ~0.1 ms whatever its size, and per sample
``benchmarks/results/live_latency.json["medians"]["kernel_64_us"]`` in batches of 64):
the batching adapts to the load. The kernel's result does
not depend on how the samples are cut into batches.

The stream as it comes (:class:`StreamConfig`):

- **time**: t = (utime − utime of the run's first message) × 1e-6 s; a log of the run
  has the same times;
- **duplicates and out-of-order** ``utime`` (not after the last accepted one) are
  discarded and counted;
- **drops** (a step longer than ``gap`` × the sample period h): an invalid (NaN) sample
  is fed at the first lost instant (and every 0.5 s across a long gap, so that the
  record stays a log without pauses), so that nothing is integrated over the gap and
  monitoring resumes at the next message — the kernel's invalid-data rule; counted and
  reported; a message lost now and then (a step of :data:`LOST_STEP` to ``gap`` × h) is
  counted and integrated across;
- **the period**: a given ``sample_period`` is checked against the median step of the
  first ``check_samples`` messages (a ``utime`` not in µs is refused as such);
- **NaN or inf values**: the kernel's invalid-data rule (the samples are skipped,
  monitoring restarts after them);
- **a restart** (``utime`` back by more than ``restart_jump``), or a jump forward longer
  than ``new_run_after``: a new run — a fresh kernel state, a new log — said so;
- **a wrong joint count** in the first message: a ValueError before monitoring starts
  (later messages of another length are counted as malformed and dropped);
- **silence**: after ``stale_after`` s without a message the verdict says *stale*; the
  monitor keeps listening;
- **backlog**: the samples queued when a batch starts; above ``backlog_warning`` the
  monitor says it falls behind.
"""

from __future__ import annotations

import contextlib
import errno
import json
import math
import sys
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from drake_fdi._validation import check_choice, check_finite_positive, configured
from drake_fdi.diagnosis import Diagnosis, Status
from drake_fdi.lcm_messages import (
    TORQUES,
    JointMap,
    StatusCodec,
    _object_arrays,
    status_format,
    verdict_coordinates,
    verdict_message,
)

__all__ = ["WITH_GRAVITY", "LiveEvent", "LiveMonitor", "StreamConfig", "StreamStats"]

#: ``torque=`` for a driver whose commanded torque leaves out gravity (libfranka's
#: ``tau_J_d``, the FRI's torque overlay): u = the commanded field + G(q) of the model.
WITH_GRAVITY = "commanded+gravity"

#: Invalid rows across a long gap come at least this often (s): a record's rows are
#: never more than :data:`~drake_fdi.logs.MAX_SAMPLE_PERIOD` apart.
FILLER_PERIOD = 0.5
#: A given sample period more than this factor above the stream's median step is
#: refused (below, one under median / :data:`LOST_STEP`: every step would be a loss).
PERIOD_TOLERANCE = 10.0
#: A step of at least this many periods (and at most ``gap``) lost messages one at a
#: time: counted, integrated across.
LOST_STEP = 1.5
#: The record's files (besides the logs ``log.csv``, ``log-2.csv``, ...).
RECORD_FILES = ("session.json", "verdicts.jsonl", "diagnosis.json")


@dataclass
class StreamConfig:
    """How the live monitor takes a robot's stream (see the module docstring).

    Args:
        sample_period: the robot's sample period h (s); None: the median step of the
            first ``estimate_samples`` messages (held back until then).
        estimate_samples: how many steps estimate h when ``sample_period`` is None.
        check_samples: with ``sample_period`` given, how many first steps check it (held
            back until then): a ``sample_period`` outside (median / :data:`LOST_STEP`,
            :data:`PERIOD_TOLERANCE` × median] of their steps, or a median outside
            1e-5 s to 1 s (``utime`` not in microseconds), is a ValueError.
        gap: a step longer than ``gap`` × h is a drop (messages lost), > 1.
        restart_jump: ``utime`` going back by more than this (s) is a restart of the
            robot (a new run); by less, the message is out of order (discarded).
        new_run_after: a step forward longer than this (s) — the robot was stopped, or
            its clock jumped — starts a new run as a restart does.
        stale_after: seconds without a message (wall clock) after which the verdict
            says stale.
        publish_period: seconds between two verdict messages (50 Hz by default), and
            one at each change of verdict.
        max_batch: the most samples per kernel update.
        backlog_warning: samples queued beyond which the monitor says it falls behind.
        note_period: seconds between two printed notes of the same kind (drops,
            discarded or invalid samples: all are counted and journaled).
    """

    sample_period: float | None = None
    estimate_samples: int = 100
    check_samples: int = 10
    gap: float = 2.0
    restart_jump: float = 1.0
    new_run_after: float = 60.0
    stale_after: float = 0.25
    publish_period: float = 0.02
    max_batch: int = 512
    backlog_warning: int = 1000
    note_period: float = 5.0

    def validate(self) -> None:
        if self.sample_period is not None:
            self.sample_period = check_finite_positive("sample_period", self.sample_period)
        for name in ("estimate_samples", "check_samples", "max_batch", "backlog_warning"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int | np.integer) or value < 1:
                raise ValueError(f"{name} must be an integer >= 1, got {value!r}")
        if not (isinstance(self.gap, int | float) and self.gap > 1 and math.isfinite(self.gap)):
            raise ValueError(f"gap must be a finite number > 1, got {self.gap!r}")
        for name in (
            "restart_jump",
            "new_run_after",
            "stale_after",
            "publish_period",
            "note_period",
        ):
            setattr(self, name, check_finite_positive(name, getattr(self, name)))


@dataclass
class StreamStats:
    """What came in (totals over the session).

    Attributes:
        messages: messages received.
        samples: samples fed to the kernel from messages.
        invalid: of them, with NaN, inf or absurd values.
        duplicates: messages with the ``utime`` of the last accepted one (discarded).
        out_of_order: messages with an earlier ``utime`` (discarded).
        malformed: messages that are not the expected type or joint count (dropped).
        gaps: steps longer than ``gap`` × h.
        lost: the messages lost (estimated as step / h − 1, at least 1 each): in the gaps,
            and in steps of :data:`LOST_STEP` × h up to ``gap`` × h (a message lost now
            and then: integrated across, no gap).
        lost_short: of them, the messages lost in such short steps.
        lost_time: the gaps' duration (s).
        restarts: robot restarts (``utime`` back by more than ``restart_jump``).
        new_runs: runs started after a long pause (``utime`` ahead by more than
            ``new_run_after``).
        stale: times the stream fell silent for ``stale_after`` s.
        max_backlog: the most samples queued when a batch started.
        batches: kernel updates.
    """

    messages: int = 0
    samples: int = 0
    invalid: int = 0
    duplicates: int = 0
    out_of_order: int = 0
    malformed: int = 0
    gaps: int = 0
    lost: int = 0
    lost_short: int = 0
    lost_time: float = 0.0
    restarts: int = 0
    new_runs: int = 0
    stale: int = 0
    max_backlog: int = 0
    batches: int = 0

    @property
    def discarded(self) -> int:
        return self.duplicates + self.out_of_order + self.malformed


@dataclass(frozen=True)
class LiveEvent:
    """Something the monitor says: a change of verdict or of the stream.

    Attributes:
        kind: ``"start"``, ``"period"``, ``"verdict"``, ``"gap"``, ``"lost"``, ``"discarded"``,
            ``"invalid"``,
            ``"restart"``, ``"new_run"``, ``"stale"``, ``"resumed"``, ``"behind"``,
            ``"caught_up"``, ``"malformed"`` or ``"stop"``.
        text: one line for people.
        t: the robot time (s in the run) it refers to, or None.
        run: the run (1, 2, ... after restarts).
        wall: the wall-clock time (Unix s).
        data: plain data (JSON-ready).
        printed: whether it is one to print (notes of a kind are rate-limited).
    """

    kind: str
    text: str
    t: float | None
    run: int
    wall: float
    data: dict
    printed: bool = True

    def line(self) -> str:
        when = "" if self.t is None else f"t = {self.t:.4f} s: "
        return f"{when}{self.text}"

    def to_dict(self) -> dict:
        return {
            "event": self.kind,
            "t": self.t,
            "run": self.run,
            "wall": self.wall,
            "text": self.text,
            **self.data,
        }


class _Run:
    """One run of the robot: a kernel state from its first message on."""

    def __init__(self, index: int, origin: int, state, log: str | None):
        self.index, self.origin, self.state, self.log = index, origin, state, log
        self.last: int | None = None  # utime of the last accepted message
        self.samples = 0  # rows fed (messages and invalid fillers)
        self.pending: list = []  # (utime, x, u, receipt) before h is known


class LiveMonitor:
    """The energy monitor on a robot's LCM status stream (see the module docstring).

    Use it in a loop of your own — ``monitor.poll(lcm, timeout)`` receives, processes
    and publishes for up to ``timeout`` s — or feed it messages
    (``monitor.handle(bytes_or_message)``, then ``monitor.process()``), and
    ``monitor.close()`` at the end (it writes the record's diagnosis)::

        lcm = DrakeLcm("udpm://239.255.76.67:7667?ttl=0")
        monitor = LiveMonitor(plant, model, threshold=calibration, message="panda",
                              publish="FDI_STATUS", record="monitor/", report=print)
        try:
            while True:
                monitor.poll(lcm, 0.1)
        finally:
            monitor.close()

    Args:
        plant: the robot's finalized MultibodyPlant.
        model: the monitor's model: an :class:`~drake_fdi.model.EnergyModel` (inertias
            and friction, e.g. identified) or a friction model (eq. 2; the plant's own
            inertias).
        threshold: a constant th (J), a :class:`~drake_fdi.calibration.
            ThresholdCalibration` or a :class:`~drake_fdi.kernel.ThresholdModel`.
        message: ``"panda"`` or ``"iiwa"`` (:data:`~drake_fdi.lcm_messages.
            STATUS_FORMATS`).
        torque: which torque of the message is u: ``"commanded"`` (default: what the
            controller asked; a loss of the actuator shows), ``"measured"``, or
            ``"commanded+gravity"`` (:data:`WITH_GRAVITY`: the commanded torque plus the
            model's G(q), for drivers that compensate gravity themselves).
        joint_map: the plant's joint names in the message's order (default: see
            :class:`~drake_fdi.lcm_messages.JointMap`).
        channel: the status channel (default the message's, e.g. ``PANDA_STATUS``).
        publish: the channel of the verdict message, or None.
        record: a folder for the record (created; it must not hold one already), or
            None.
        report: called with each event's line to print (e.g. ``print``), or None.
        stream: the :class:`StreamConfig`.
        window, patterns, isolator, detection_period, config: as for
            :func:`~drake_fdi.offline.analyze_log`.
        record_latency: keep each sample's latency from receipt to verdict
            (:meth:`latencies`; for benchmarks).
    """

    def __init__(
        self,
        plant,
        model,
        *,
        threshold=0.02,
        message="panda",
        torque: str = "commanded",
        joint_map=None,
        channel: str | None = None,
        publish: str | None = None,
        record=None,
        report=None,
        stream: StreamConfig | None = None,
        window: float | None = None,
        patterns=None,
        isolator=None,
        detection_period: float | None = None,
        config=None,
        record_latency: bool = False,
    ):
        from drake_fdi.offline import monitor_of_log

        self.format = status_format(message)
        self.torque = check_choice("torque", torque, (*TORQUES, WITH_GRAVITY))
        self._field = "commanded" if self.torque == WITH_GRAVITY else self.torque
        self.stream = configured(StreamConfig, stream, {}, who="LiveMonitor: stream")
        self.channel = self.format.channel if channel is None else _channel("channel", channel)
        self.publish_channel = None if publish is None else _channel("publish", publish)
        if report is not None and not callable(report):
            raise ValueError(f"report must be callable (e.g. print), got {report!r}")
        self.report = report
        self.kernel = monitor_of_log(
            plant,
            model=model,
            window=window,
            threshold=threshold,
            patterns=patterns,
            isolator=isolator,
            detection_period=detection_period,
            config=config,
        )
        self.plant = plant
        self.joints = JointMap(plant, self.format, joint_map)
        self.labels = self.kernel.labels
        self.coordinates = verdict_coordinates(self.labels if self.kernel.m else ())
        self._offsets = _offsets(self.kernel.output_sizes())
        self.record = None if record is None else LiveRecord(record, plant, self)
        self.stats = StreamStats()
        self.period = self.stream.sample_period
        self.measured_period: float | None = None  # the median step of the first messages
        self._period_checked = False
        self._queue: list = []
        self._receipts: list[int] = []
        self._codec: StatusCodec | None = None
        self._run: _Run | None = None
        self._runs: list[dict] = []
        self._verdict_key = None
        self._verdict_changed = False
        self._last_receipt: float | None = None
        self._stale: bool | None = None
        self._behind = False
        self._next_publish = 0.0
        self._noted: dict[str, float] = {}
        self._subscribed: set[int] = set()
        self._lcm = None  # the last one polled: close() publishes the final verdict there
        self._latency: list[np.ndarray] | None = [] if record_latency else None
        self.events: list[LiveEvent] = []  # the last 1000
        self.closed = False
        self._warm_up()
        self._made = time.monotonic()

    # -- input -----------------------------------------------------------------------
    def subscribe(self, lcm) -> None:
        """Subscribes to :attr:`channel` on ``lcm`` (a DrakeLcm; once per object).

        Args:
            lcm: the ``pydrake.lcm.DrakeLcm`` to receive on; a second call with the same
                object does nothing.
        """
        if id(lcm) in self._subscribed:
            return
        lcm.Subscribe(self.channel, self._on_message)
        self._subscribed.add(id(lcm))

    def _on_message(self, data: bytes) -> None:
        """The LCM handler: queue the bytes and their receipt time, nothing else."""
        self._queue.append(data)
        self._receipts.append(time.perf_counter_ns())

    def handle(self, message) -> None:
        """Queues one status message: its encoded bytes, or a decoded ``lcmt_*_status``.
        :meth:`process` (or :meth:`poll`) feeds what is queued to the kernel.

        Args:
            message: the encoded bytes of a status message of the monitor's ``message``
                type (as LCM hands them), or that type's decoded object (e.g. a
                ``drake.lcmt_panda_status``). One that does not fit is dropped as
                malformed when processed (the first one: a ValueError).
        """
        self._queue.append(message)
        self._receipts.append(time.perf_counter_ns())

    def silence(self) -> float:
        """Seconds (wall clock) since the last message was processed, or since the
        monitor was made when none has come."""
        heard = self._last_receipt if self._last_receipt is not None else self._made
        return time.monotonic() - heard

    @property
    def backlog(self) -> int:
        """Messages received and not processed yet."""
        return len(self._queue)

    def poll(self, lcm, timeout: float = 0.0) -> int:
        """Receives on ``lcm`` for up to ``timeout`` s, processing messages as they come
        and publishing the verdict when due; returns the samples processed.

        Args:
            lcm: the ``pydrake.lcm.DrakeLcm`` to receive on (subscribed at the first
                call, :meth:`subscribe`) and to publish the verdict on; :meth:`close`
                publishes the last verdict there too.
            timeout: how long to receive (s of wall clock), finite and ≥ 0; 0: one pass
                over what has arrived.
        """
        timeout = float(timeout)
        if not timeout >= 0 or not math.isfinite(timeout):
            raise ValueError(f"timeout must be a finite number >= 0, got {timeout!r}")
        self._check_open()
        self.subscribe(lcm)
        self._lcm = lcm
        end = time.monotonic() + timeout
        done = 0
        while True:
            if not self._queue:
                now = time.monotonic()
                wait = min(end, self._next_publish if self.publish_channel else end) - now
                if wait > 0:
                    started = time.monotonic()
                    handled = lcm.HandleSubscriptions(max(1, math.ceil(wait * 1000)))
                    # A provider that does not block (a log file at its end): no spinning.
                    if not handled and time.monotonic() - started < 0.5 * wait:
                        time.sleep(min(wait, 0.001))
            while len(self._queue) < self.stream.max_batch and lcm.HandleSubscriptions(0):
                pass
            if self._queue:
                done += self.process()
            self.tick(lcm)
            if time.monotonic() >= end:
                return done

    # -- processing ------------------------------------------------------------------
    def process(self) -> int:
        """Feeds the queued messages to the kernel (in batches of at most
        ``max_batch``); returns the samples fed.

        Raises:
            ValueError: the first message does not match the monitor (another message
                type, or a joint count other than the joint map's) — before monitoring
                starts.
        """
        self._check_open()
        fed = 0
        backlog = len(self._queue)
        if backlog:
            self.stats.max_backlog = max(self.stats.max_backlog, backlog)
            self._note_backlog(backlog)
        while self._queue:
            take = self.stream.max_batch
            items, self._queue = self._queue[:take], self._queue[take:]
            receipts, self._receipts = self._receipts[:take], self._receipts[take:]
            self.stats.messages += len(items)
            self._last_receipt = time.monotonic()  # heard: not silent (even if held back)
            decoded = self._decode(items, receipts)
            if decoded is not None:
                fed += self._accept(*decoded)
        return fed

    def _decode(self, items, receipts):
        """(utime, x, u, receipt) of queued messages; malformed ones dropped."""
        if self._codec is None:
            self._codec = self._first_codec(items[0])
        codec = self._codec
        size = codec.size
        fast = all(isinstance(b, bytes) and len(b) == size for b in items)
        if fast:
            try:
                data = codec.decode(items)
            except ValueError:
                fast = False
        if fast:
            utime, position, velocity, torque = codec.arrays(data, self._field)
            receipt = np.array(receipts, dtype=np.int64)
        else:
            rows, keep = [], []
            for k, item in enumerate(items):
                row = self._decode_one(item)
                if row is not None:
                    rows.append(row)
                    keep.append(k)
            if not rows:
                return None
            utime = np.array([r[0] for r in rows], dtype=np.int64)
            position, velocity, torque = (np.array([r[i] for r in rows]) for i in (1, 2, 3))
            receipt = np.array(receipts, dtype=np.int64)[keep]
        x, u = self.joints.samples(position, velocity, torque)
        if self.torque == WITH_GRAVITY:
            self._add_gravity(x, u)
        return utime, x, u, receipt

    def _add_gravity(self, x, u) -> None:
        """u += G(q) of the model on the message's actuators (valid rows only: Drake
        ends the process on a non-finite state)."""
        valid = _valid_rows(x, u)
        if not valid.any():
            return
        driven = self.joints._driven
        if not hasattr(self, "_gravity_rows"):
            from drake_fdi._plant import actuated_joint_indices

            self._gravity_rows = actuated_joint_indices(self.plant)[0][driven]
        g = self.kernel.lagrangian.gravity(x[valid, : self.kernel.nq])
        u[np.ix_(valid, driven)] += g[:, self._gravity_rows]

    def _first_codec(self, item) -> StatusCodec:
        """The codec of the first message; ValueError if it does not fit the monitor."""
        where = f"the first message on {self.channel}"
        if isinstance(item, bytes | bytearray | memoryview):
            try:
                _, n = StatusCodec.header(self.format, item)
            except ValueError as e:
                raise ValueError(
                    f"{where} is {e} (is --message {self.format.name} right?)"
                ) from None
        else:
            _, n, *_ = _object_arrays(self.format, item, self._field)
        self.joints.check_num_joints(n, where=where)
        return StatusCodec(self.format, n)

    def _decode_one(self, item):
        """(utime, position, velocity, torque) of one message, or None (malformed)."""
        try:
            if isinstance(item, bytes | bytearray | memoryview):
                item = bytes(item)
                _, n = StatusCodec.header(self.format, item)
                self.joints.check_num_joints(n)
                if len(item) != self._codec.size:
                    raise ValueError(f"{len(item)} bytes, expected {self._codec.size}")
                utime, p, v, tau = self._codec.arrays(self._codec.decode([item]), self._field)
                return int(utime[0]), p[0], v[0], tau[0]
            utime, n, p, v, tau = _object_arrays(self.format, item, self._field)
            self.joints.check_num_joints(n)
            return utime, p, v, tau
        except ValueError as e:
            self.stats.malformed += 1
            self._event("malformed", f"stream: a malformed message dropped ({e})", None, noted=True)
            return None

    def _accept(self, utime, x, u, receipt) -> int:
        """Orders, splits at restarts, fills gaps and feeds; returns the rows fed."""
        fed = 0
        jump = round(self.stream.restart_jump * 1e6)
        pause = round(self.stream.new_run_after * 1e6)
        while len(utime):
            if self._run is None:
                self._start_run(int(utime[0]), reason="start")
            run = self._run
            last = run.last if run.last is not None else int(utime[0]) - 1
            if run.pending:
                last = max(last, int(run.pending[-1][0][-1]))
            before = np.maximum.accumulate(np.concatenate([[last], utime[:-1]]))
            back = before - utime > jump
            ahead = utime - before > pause
            split = np.flatnonzero(back | ahead)
            k = int(split[0]) if len(split) else len(utime)
            if k:
                fed += self._take(run, utime[:k], x[:k], u[:k], receipt[:k], before[:k])
            if k == len(utime):
                break
            t_old = None if run.last is None else (run.last - run.origin) * 1e-6
            if back[k]:
                self.stats.restarts += 1
                reason = (
                    f"the robot restarted (utime went back by {(before[k] - utime[k]) * 1e-6:.6g} "
                    f"s): a new run, a fresh monitor"
                )
                kind = "restart"
            else:
                self.stats.new_runs += 1
                reason = (
                    f"the stream paused for {(utime[k] - before[k]) * 1e-6:.6g} s (more than "
                    f"{self.stream.new_run_after:g} s): a new run, a fresh monitor"
                )
                kind = "new_run"
            self._end_run()
            self._event(kind, reason, t_old)
            self._start_run(int(utime[k]), reason=kind)
            utime, x, u, receipt = utime[k:], x[k:], u[k:], receipt[k:]
        return fed

    def _take(self, run, utime, x, u, receipt, before) -> int:
        """Discards duplicates and out-of-order messages; feeds the rest."""
        dup = utime == before
        late = utime < before
        if dup.any() or late.any():
            n_dup, n_late = int(dup.sum()), int(late.sum())
            self.stats.duplicates += n_dup
            self.stats.out_of_order += n_late
            keep = ~(dup | late)
            k = int(np.flatnonzero(dup | late)[0])
            self._event(
                "discarded",
                f"stream: discarded {n_dup} duplicate and {n_late} out-of-order message(s) "
                f"(so far {self.stats.duplicates} and {self.stats.out_of_order})",
                (before[k] - run.origin) * 1e-6,
                noted=True,
                duplicates=n_dup,
                out_of_order=n_late,
            )
            utime, x, u, receipt = utime[keep], x[keep], u[keep], receipt[keep]
        if not len(utime):
            return 0
        if not self._period_checked:
            run.pending.append((utime, x, u, receipt))
            count = sum(len(p[0]) for p in run.pending)
            needed = (
                self.stream.estimate_samples
                if self.stream.sample_period is None
                else self.stream.check_samples
            )
            if count <= needed:
                return 0
            utime, x, u, receipt = (np.concatenate(a) for a in zip(*run.pending, strict=True))
            run.pending = []
            steps = np.diff(utime) if run.last is None else np.diff(np.r_[run.last, utime])
            self._check_period(steps[:needed])  # whatever the batches: the same h
        return self._feed(run, utime, x, u, receipt)

    def _check_period(self, steps) -> None:
        """h from the stream's first steps (µs), or the given h checked against them:
        ValueError for a ``utime`` that is not in µs or a given h more than
        :data:`PERIOD_TOLERANCE` × off the median step — before anything is fed."""
        from drake_fdi.logs import MAX_SAMPLE_PERIOD, MIN_SAMPLE_PERIOD

        median = float(np.median(steps)) * 1e-6
        first = f"the first {len(steps)} messages"
        if not MIN_SAMPLE_PERIOD <= median <= MAX_SAMPLE_PERIOD:
            raise ValueError(
                f"the stream on {self.channel}: utime must be microseconds (a sample every "
                f"{MIN_SAMPLE_PERIOD * 1e6:g} to {MAX_SAMPLE_PERIOD * 1e6:g} µs); the median "
                f"step of {first} is {median * 1e6:.6g} utime unit(s)"
                + (" (is it in milliseconds?)" if median < MIN_SAMPLE_PERIOD else "")
            )
        self.measured_period = median
        if self.period is None:
            self.period = median
            self._event(
                "period",
                f"stream: sample period {self.period * 1e3:.4g} ms (the median step of the "
                f"first {len(steps)} messages)",
                None,
                sample_period=self.period,
            )
            self._period_checked = True
            return
        low, high = median / LOST_STEP, PERIOD_TOLERANCE * median
        if not low < self.period <= high:
            raise ValueError(
                f"sample_period {self.period:g} s does not fit the stream on {self.channel} "
                f"(its median step over {first}: {median * 1e3:.4g} ms): it must be in "
                f"({low * 1e3:.4g} ms, {high * 1e3:.4g} ms] (below, every step would count as "
                f"lost messages; above, it is more than {PERIOD_TOLERANCE:g} x off); give the "
                "robot's sample period, or none to measure it"
            )
        self._period_checked = True

    def _feed(self, run, utime, x, u, receipt) -> int:
        """Gaps filled with invalid rows, then the kernel and the record."""
        h_us = max(1, round(self.period * 1e6))
        prev = np.r_[run.last if run.last is not None else utime[0], utime[:-1]]
        steps = utime - prev
        long = steps > self.stream.gap * h_us
        gaps = np.flatnonzero(long)
        n_messages = len(utime)
        short = (steps >= LOST_STEP * h_us) & ~long  # lost one (or a few) at a time
        if short.any():
            lost = np.maximum(1, np.rint(steps[short] / h_us).astype(np.int64) - 1)
            k = int(np.flatnonzero(short)[0])
            self.stats.lost += int(lost.sum())
            self.stats.lost_short += int(lost.sum())
            self._event(
                "lost",
                f"stream: {int(lost.sum())} message(s) lost one at a time (steps of "
                f"{self.stream.gap:g} periods or less; {self.stats.lost} lost so far): "
                "integrated across them, monitoring goes on",
                (int(prev[k]) - run.origin) * 1e-6,
                noted=True,
                lost=int(lost.sum()),
            )
        invalid_rows = ~_valid_rows(x, u)
        t_invalid = (
            (int(utime[np.argmax(invalid_rows)]) - run.origin) * 1e-6
            if invalid_rows.any()
            else None
        )
        if gaps.size:
            fillers = []
            for k in gaps.tolist():
                a, b = int(prev[k]), int(utime[k])
                count = max(1, math.ceil((b - a - h_us) / (FILLER_PERIOD * 1e6)))
                times = a + h_us + round(FILLER_PERIOD * 1e6) * np.arange(count, dtype=np.int64)
                fillers.append((k, times[times < b]))
                lost = max(1, round((b - a) / h_us) - 1)
                self.stats.gaps += 1
                self.stats.lost += lost
                self.stats.lost_time += (b - a) * 1e-6
                self._event(
                    "gap",
                    f"stream: {lost} message(s) lost ({(b - a) * 1e-3:.4g} ms without data; "
                    f"{self.stats.gaps} gap(s), {self.stats.lost} lost so far): no energy "
                    "counted across it, monitoring resumes at the next message",
                    (a - run.origin) * 1e-6,
                    noted=True,
                    duration=(b - a) * 1e-6,
                    lost=lost,
                )
            at = np.concatenate([np.full(len(f), k) for k, f in fillers])
            filler_times = np.concatenate([f for _, f in fillers])
            utime = np.insert(utime, at, filler_times)
            x = np.insert(x, at, np.nan, axis=0)
            u = np.insert(u, at, np.nan, axis=0)
        if invalid_rows.any():
            n_bad = int(invalid_rows.sum())
            self.stats.invalid += n_bad
            self._event(
                "invalid",
                f"stream: {n_bad} sample(s) with NaN, inf or absurd values ({self.stats.invalid}"
                " so far): skipped, monitoring restarts at the next valid sample",
                t_invalid,
                noted=True,
                samples=n_bad,
            )
        t = (utime - run.origin) * 1e-6
        if gaps.size or invalid_rows.any():
            self._update_in_stretches(run, t, x, u)
        else:
            self.kernel.update(run.state, t, x, u)
        done = time.perf_counter_ns()
        if self._latency is not None:
            self._latency.append(np.stack([receipt, np.full(len(receipt), done)]))
        run.last = int(utime[-1])
        run.samples += len(t)
        self.stats.samples += n_messages
        self.stats.batches += 1
        if self.record is not None:
            self.record.samples(t, x, u)
        self._check_verdict(run, float(t[-1]))
        return len(t)

    def _update_in_stretches(self, run, t, x, u) -> None:
        """The kernel fed up to each invalid stretch, then from it: a batch never holds
        valid samples before an invalid one. (MonitorKernel.update applies a restart's
        effects — the window refilled, the isolator's gap — to its whole batch, so the
        decision instants before the gap in the same batch would see them; cut there,
        the result is that of sample-by-sample feeding.)"""
        valid = _valid_rows(x, u)
        previous = self.kernel.layout.view(run.state).clock[2] > 0.5 or run.samples == 0
        starts = np.flatnonzero(~valid & np.r_[previous, valid[:-1]])
        cuts = [0, *starts[starts > 0].tolist(), len(t)]
        for a, b in zip(cuts[:-1], cuts[1:], strict=True):
            if b > a:
                self.kernel.update(run.state, t[a:b], x[a:b], u[a:b])

    # -- runs ------------------------------------------------------------------------
    def _start_run(self, origin: int, *, reason: str) -> None:
        index = len(self._runs) + 1
        log = None if self.record is None else self.record.start_run(index, origin)
        self._run = _Run(index, origin, self.kernel.initial_state(), log)
        self._verdict_key = None
        if reason == "start":
            self._event(
                "start",
                f"monitoring {self.channel}: {self.joints.describe()}; u = the "
                f"{self.torque} torque ({self.format.torque[self._field]}"
                + (" + the model's G(q)" if self.torque == WITH_GRAVITY else "")
                + f"); t = 0 s at "
                f"utime {origin}",
                None,
                utime_origin=origin,
            )
        self._runs.append({"run": index, "utime_origin": origin, "log": log})

    def _end_run(self) -> None:
        run = self._run
        if run is None:
            return
        if run.pending:  # fewer messages than estimate h: feed them as they are
            utime, x, u, receipt = (np.concatenate(a) for a in zip(*run.pending, strict=True))
            run.pending = []
            if self.period is None:
                steps = np.diff(utime)
                self.period = float(np.median(steps)) * 1e-6 if len(steps) else 1e-3
                self._period_checked = True
            self._feed(run, utime, x, u, receipt)
        entry = self._runs[run.index - 1]
        entry.update(
            samples=run.samples,
            duration=0.0 if run.last is None else (run.last - run.origin) * 1e-6,
            diagnosis=self.kernel.diagnosis(run.state).to_dict(),
        )
        if self.record is not None:
            self.record.end_run()
        self._run = None

    # -- verdict ---------------------------------------------------------------------
    def _check_verdict(self, run, t: float) -> None:
        o = self.kernel.outputs(run.state)
        off = self._offsets
        detected = bool(o[off["detected"]] > 0.5)
        status = int(o[off["status"]]) if "status" in off else None
        final = status in (Status.ISOLATED, Status.UNKNOWN)
        isolated = (
            tuple(o[off["isolated"] : off["isolated"] + self.kernel.m] > 0.5) if final else ()
        )
        key = (detected, status, isolated)
        if key == self._verdict_key:
            return
        first = self._verdict_key is None
        self._verdict_key = key
        if first and not detected:
            return  # no fault yet: nothing to say
        self._verdict_changed = True
        diagnosis = self.kernel.diagnosis(run.state)
        if not detected:
            text = "no fault detected"
        elif status == Status.ISOLATING:
            text = (
                f"fault detected at {diagnosis.detection_time:.4f} s; isolating (the verdict "
                f"comes {self.kernel.config.isolator.horizon:g} s after the detection)"
            )
        else:
            text = diagnosis.summary()
        self._event("verdict", text, t, diagnosis=diagnosis.to_dict())

    def verdict(self) -> np.ndarray:
        """The verdict message's values (:attr:`coordinates`' order) now."""
        run = self._run
        values = np.zeros(len(self.coordinates))
        values[2] = math.nan
        if run is not None:
            o = self.kernel.outputs(run.state)
            off = self._offsets
            values[0] = (run.last - run.origin) * 1e-6 if run.last is not None else 0.0
            values[1] = o[off["detected"]]
            values[2] = o[off["detection_time"]]
            values[3] = o[off["status"]] if "status" in off else 0.0
            values[4] = o[off["valid"]]
            values[5] = o[off["fault_energy"]]
            values[6] = o[off["residual"]]
            values[7] = o[off["threshold"]]
            m = self.kernel.m
            if m:
                head = len(self.coordinates) - 2 * m
                values[head : head + m] = o[off["isolated"] : off["isolated"] + m]
                values[head + m :] = o[off["magnitude"] : off["magnitude"] + m]
        values[8] = float(bool(self._stale))
        values[9] = len(self._queue)
        values[10] = self.stats.samples
        values[11] = self.stats.lost
        values[12] = self.stats.discarded
        values[13] = len(self._runs)
        return values

    def verdict_message(self):
        """The verdict as a ``drake.lcmt_drake_signal`` (``timestamp``: the robot's
        utime of the last sample, in ms)."""
        run = self._run
        stamp = 0 if run is None or run.last is None else run.last // 1000
        return verdict_message(self.coordinates, self.verdict(), stamp)

    def tick(self, lcm=None) -> None:
        """Stale or not; publishes the verdict on ``lcm`` when it is due (every
        ``publish_period`` and at each change of verdict).

        Args:
            lcm: the ``pydrake.lcm.DrakeLcm`` to publish on (with ``publish``); None:
                nothing is published, only the staleness is updated and the record
                flushed when due.
        """
        now = time.monotonic()
        stale = self._last_receipt is None or now - self._last_receipt > self.stream.stale_after
        if stale != self._stale:
            if self._last_receipt is None:
                pass  # waiting for the first message: stale, nothing to say yet
            elif stale:
                self.stats.stale += 1
                self._event(
                    "stale",
                    f"stream: no message on {self.channel} for {self.stream.stale_after:g} s: "
                    "the verdict is stale (still listening)",
                    None,
                )
            elif self.stats.stale:
                self._event("resumed", f"stream: messages on {self.channel} again", None)
            self._stale = stale
            self._verdict_changed = True
        if self.record is not None:
            self.record.flush_if_due()
        if lcm is None or self.publish_channel is None:
            return
        if self._verdict_changed or now >= self._next_publish:
            lcm.Publish(self.publish_channel, self.verdict_message().encode())
            self._verdict_changed = False
            self._next_publish = now + self.stream.publish_period

    # -- what it concluded -----------------------------------------------------------
    def diagnosis(self) -> Diagnosis:
        """The current run's verdict (no fault before any message)."""
        if self._run is None:
            if self._runs and "diagnosis" in self._runs[-1]:
                return Diagnosis.from_dict(self._runs[-1]["diagnosis"])
            return self.kernel.diagnosis(self.kernel.initial_state())
        return self.kernel.diagnosis(self._run.state)

    @property
    def state(self):
        """The current run's kernel state (None before any message)."""
        return None if self._run is None else self._run.state

    @property
    def runs(self) -> list[dict]:
        """One entry per run: ``run``, ``utime_origin``, ``log`` (the record's file) and,
        once ended, ``samples``, ``duration``, ``diagnosis``."""
        return [dict(r) for r in self._runs]

    def latencies(self) -> np.ndarray:
        """Per sample from a message, ns from its receipt to its verdict (with
        ``record_latency``)."""
        receipt, done = self.receipts_and_verdicts()
        return done - receipt

    def receipts_and_verdicts(self) -> tuple[np.ndarray, np.ndarray]:
        """Per sample from a message, its receipt and the end of its kernel update
        (``time.perf_counter_ns()``; with ``record_latency``)."""
        if self._latency is None:
            raise ValueError("latencies: construct the LiveMonitor with record_latency=True")
        if not self._latency:
            return np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64)
        both = np.concatenate(self._latency, axis=1)
        return both[0], both[1]

    def close(self) -> Diagnosis:
        """Processes what is queued, publishes the final verdict (on the LCM last
        polled), ends the run and closes the record (its diagnosis.json); returns the
        last run's diagnosis. Idempotent."""
        if self.closed:
            return self.diagnosis()
        try:
            if self._queue:
                self.process()
        finally:
            if self._lcm is not None and self.publish_channel is not None:
                self._lcm.Publish(self.publish_channel, self.verdict_message().encode())
            self._end_run()
            self.closed = True
            self._event(
                "stop",
                f"stopped: {self.stats.messages} messages, {self.stats.samples} samples; "
                + self.diagnosis().summary(),
                None,
                stream=asdict(self.stats),
            )
            if self.record is not None:
                self.record.close(self)
        return self.diagnosis()

    def __enter__(self) -> LiveMonitor:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # -- notes -----------------------------------------------------------------------
    def _event(self, kind, text, t, *, noted: bool = False, **data) -> LiveEvent:
        now = time.monotonic()
        printed = True
        if noted:
            last = self._noted.get(kind)
            printed = last is None or now - last >= self.stream.note_period
            if printed:
                self._noted[kind] = now
        run = self._run.index if self._run is not None else len(self._runs)
        event = LiveEvent(kind, text, t, run, time.time(), data, printed)
        self.events.append(event)
        if len(self.events) > 1000:
            del self.events[:-1000]
        if self.record is not None:
            self.record.event(event)
        if printed and self.report is not None:
            self.report(event.line())
        return event

    def _note_backlog(self, backlog: int) -> None:
        warning = self.stream.backlog_warning
        if backlog > warning and not self._behind:
            self._behind = True
            self._event(
                "behind",
                f"stream: falling behind: {backlog} samples queued (more than {warning})",
                None,
                backlog=backlog,
            )
        elif self._behind and backlog <= warning // 4:
            self._behind = False
            self._event("caught_up", f"stream: caught up ({backlog} samples queued)", None)

    def _check_open(self) -> None:
        if self.closed:
            raise ValueError("the LiveMonitor is closed")

    def _warm_up(self) -> None:
        """Runs the kernel once on a scratch state (lazy caches, the batched regressor),
        so that the first real samples are not slow."""
        kernel = self.kernel
        state = kernel.initial_state()
        n = 80
        h = 1e-3
        t = h * np.arange(1, n + 1)
        x = np.zeros((n, kernel.nx))
        x[:, kernel.nq :] = 0.1
        u = np.zeros((n, kernel.nu))
        kernel.update(state, t[:40], x[:40], u[:40])
        for k in range(40, n):
            kernel.update(state, t[k : k + 1], x[k : k + 1], u[k : k + 1])
        kernel.outputs(state)
        kernel.diagnosis(state)


class LiveRecord:
    """The live monitor's record in a folder (see :class:`LiveMonitor`):

    - ``log.csv`` (``log-2.csv``, ... after restarts): the samples the kernel received,
      as :func:`~drake_fdi.logs.load_log` reads them (every 1-dof joint's ``q:`` and
      ``v:``, every actuator's ``u:``; an all-NaN row where messages were lost),
      appended as they come;
    - ``verdicts.jsonl``: every event (changes of verdict, of the stream), one JSON
      object a line;
    - ``session.json``: the monitor's settings and runs (rewritten whole at each run);
    - ``diagnosis.json``: on :meth:`LiveMonitor.close`, the diagnosis of each run and
      the stream's statistics (written whole).

    A ``kill -9`` loses at most the last 0.25 s of samples (a power loss up to 1 s
    more); every line in the files is whole, also on a full disk: then the record stops
    (:attr:`failure`, said once on stderr by :attr:`warn`), the monitor goes on, and
    :meth:`close` still tries ``session.json`` and ``diagnosis.json``.
    """

    def __init__(self, folder, plant, monitor: LiveMonitor):
        from drake_fdi._plant import actuator_joint_names
        from drake_fdi.logs import _csv_joints

        if str(folder) == "":  # Path("") would record into the current folder
            raise ValueError("record must name a folder, got ''")
        self.path = Path(folder)
        if self.path.exists() and not self.path.is_dir():
            raise ValueError(f"record {str(self.path)!r} exists and is not a folder")
        if self.path.is_dir():
            held = sorted(
                p.name for p in self.path.iterdir() if p.name in RECORD_FILES or _is_log(p.name)
            )
            if held:
                raise ValueError(
                    f"record {str(self.path)!r} already holds a monitor record ({held[0]}); "
                    "choose another folder or remove it"
                )
        full = None
        try:
            self.path.mkdir(parents=True, exist_ok=True)
        except OSError as e:
            if e.errno not in (errno.ENOSPC, errno.EDQUOT):
                raise ValueError(
                    f"record {str(self.path)!r} cannot be created: {e.strerror or e}"
                ) from None
            full = e  # a full disk: monitored all the same, without a record
        joints = _csv_joints(plant, f"record {str(self.path)!r}: the plant")
        nq = plant.num_positions()
        self.header = ["time", *(f"q:{n}" for n in joints), *(f"v:{n}" for n in joints)]
        self.header += [f"u:{n}" for n in actuator_joint_names(plant)]
        self._q = np.array([j.position_start() for j in joints.values()], dtype=int)
        self._v = nq + np.array([j.velocity_start() for j in joints.values()], dtype=int)
        self.monitor = monitor
        self.syncer = None
        self.events = None  # opened with the first run (a first message that does not
        self._early: list[dict] = []  # fit the monitor leaves nothing but the folder)
        self.log = None
        self.logs: list[str] = []
        self.extra: dict = {}
        self.failure: str | None = None  # the line said when the record could not be written
        self.diagnosis_written = False
        self.warn = _stderr_line
        if full is not None:
            self._failed(self.path.name, full)

    def _open(self) -> None:
        from drake_fdi._journal import JsonLinesJournal, Syncer

        if self.events is None and self.failure is None:
            if self.syncer is None:
                self.syncer = Syncer()
            try:
                self.events = JsonLinesJournal(self.path / "verdicts.jsonl", self.syncer)
                for entry in self._early:
                    self.events.append(entry)
            except OSError as e:
                self._failed("verdicts.jsonl", e)
            self._early.clear()

    def _failed(self, name: str, error: OSError) -> None:
        """The record cannot be written (a full disk, ...): says so once (stderr, one
        line) and stops writing its journals, which end with their last whole line; the
        monitor goes on. :meth:`close` still tries ``diagnosis.json``."""
        if self.failure is not None:
            return
        self.failure = (
            f"record {str(self.path)!r}: cannot write {name} ({error.strerror or error}): the "
            "record stops here (every line in it whole); monitoring and publishing go on"
        )
        for journal in (self.log, self.events):
            if journal is not None:
                journal._pending = []  # what a full disk did not take is not tried again
                with contextlib.suppress(OSError):
                    journal.close()
                    if not journal.size:  # it holds nothing: no file rather than an empty one
                        journal.path.unlink()
        self.log = self.events = None
        self.extra = {**self.extra, "record_failure": self.failure}
        self.warn(self.failure)

    def start_run(self, index: int, origin: int) -> str | None:
        """Opens the run's log; returns its name (None when the record cannot be
        written)."""
        from drake_fdi._journal import CsvJournal

        self._open()
        if self.failure is not None:
            return None
        name = "log.csv" if index == 1 else f"log-{index}.csv"
        try:
            self.log = CsvJournal(self.path / name, self.header, syncer=self.syncer)
        except OSError as e:
            self._failed(name, e)
            return None
        self.logs.append(name)
        self._write_session(index, origin, name)
        return name

    def samples(self, t, x, u) -> None:
        if self.log is None:
            return
        rows = np.empty((len(t), len(self.header)))
        rows[:, 0] = t
        nj = len(self._q)
        rows[:, 1 : 1 + nj] = x[:, self._q]
        rows[:, 1 + nj : 1 + 2 * nj] = x[:, self._v]
        rows[:, 1 + 2 * nj :] = u
        try:
            self.log.append(rows)
        except OSError as e:
            self._failed(self.log.path.name, e)

    def event(self, event: LiveEvent) -> None:
        if self.failure is not None:
            return
        if self.events is None:
            self._early.append(event.to_dict())
            return
        try:
            self.events.append(event.to_dict())
        except OSError as e:
            self._failed("verdicts.jsonl", e)

    def flush_if_due(self) -> None:
        """Writes the rows waiting in memory once they have waited ``write_period``."""
        log = self.log
        if (
            log is not None
            and log._pending
            and time.monotonic() - log._last_write >= log.write_period
        ):
            try:
                log.flush()
            except OSError as e:
                self._failed(log.path.name, e)

    def end_run(self) -> None:
        if self.log is not None:
            log, self.log = self.log, None
            try:
                log.close()
            except OSError as e:
                self.log = log
                self._failed(log.path.name, e)

    def _session(self) -> dict:
        m = self.monitor
        return {
            "writer": "drake_fdi live monitor",
            "channel": m.channel,
            "message": m.format.name,
            "torque": m.torque,
            "torque_field": m.format.torque[m._field]
            + (" + G(q)" if m.torque == WITH_GRAVITY else ""),
            "joints": list(m.joints.names),
            "joint_map": m.joints.how,
            "at_rest": list(m.joints.at_rest),
            "sample_period": m.period,
            "measured_period": m.measured_period,
            "stream": asdict(m.stream),
            "window": m.kernel.window,
            "pattern_labels": list(m.labels),
            "runs": m.runs,
            **self.extra,
        }

    def _write(self, name: str, data: dict) -> bool:
        """``name`` written whole (atomically), or False (said once) when it cannot be."""
        from drake_fdi._journal import write_atomic

        try:
            write_atomic(self.path / name, json.dumps(data, indent=2, default=str) + "\n")
        except OSError as e:
            self._failed(name, e)
            return False
        return True

    def _write_session(self, index, origin, name) -> None:
        if self.failure is not None:
            return
        session = self._session()
        session["runs"] = [*session["runs"], {"run": index, "utime_origin": origin, "log": name}]
        self._write("session.json", session)

    def close(self, monitor: LiveMonitor) -> None:
        """Ends the run's log and writes ``session.json`` and ``diagnosis.json`` — those
        two also after the record failed (if they can be written: a full disk may have
        room again, or room for them)."""
        self._open()
        self.end_run()
        runs = monitor.runs
        last = runs[-1]["diagnosis"] if runs else monitor.diagnosis().to_dict()
        out = {
            "diagnosis": last,
            "summary": Diagnosis.from_dict(last).summary(),
            "runs": runs,
            "stream": {**asdict(monitor.stats), "discarded": monitor.stats.discarded},
            "sample_period": monitor.period,
            **self.extra,
        }
        if self.path.is_dir():
            self._write("session.json", self._session())
            if self._write("diagnosis.json", out):
                self.diagnosis_written = True
        if self.events is not None:
            try:
                self.events.close()
            except OSError as e:
                self._failed("verdicts.jsonl", e)
        if self.syncer is not None:
            self.syncer.stop()


def _valid_rows(x, u) -> np.ndarray:
    """The kernel's rule: a row is valid when Σx² and Σu² are below VALID_LIMIT²."""
    from drake_fdi._numeric import VALID_LIMIT_SQUARED

    with np.errstate(invalid="ignore", over="ignore"):
        return (np.einsum("ij,ij->i", x, x) < VALID_LIMIT_SQUARED) & (
            np.einsum("ij,ij->i", u, u) < VALID_LIMIT_SQUARED
        )


def _stderr_line(line: str) -> None:
    print(line, file=sys.stderr, flush=True)


def _is_log(name: str) -> bool:
    return name == "log.csv" or (name.startswith("log-") and name.endswith(".csv"))


def _offsets(sizes: dict) -> dict:
    out, at = {}, 0
    for name, size in sizes.items():
        out[name] = at
        at += size
    return out


def _channel(name: str, value) -> str:
    if not isinstance(value, str) or not value.strip() or any(c.isspace() for c in value):
        raise ValueError(f"{name} must be an LCM channel name (no spaces), got {value!r}")
    return value
