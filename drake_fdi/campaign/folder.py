"""The campaign folder DIR: one campaign at a time, one record a file, resumable.

- ``DIR/campaign.lock``: held (an exclusive ``flock``) by the one process writing into
  DIR, and holding its pid, host, start time and campaign. A second writer is refused
  with one line naming the holder. A lock left by a process that is gone (``kill -9``)
  is taken over, saying so; one left by another host is refused (this host cannot tell
  whether it still runs), and so is one whose content does not read (it is all that says
  which host holds it).
- ``DIR/campaign.yaml``: the config of the campaign (as given).
- ``DIR/runs/run-NNNNN.json``: one :class:`~drake_fdi.campaign.records.RunRecord` a run,
  written atomically (a temporary file, then a rename), carrying its campaign's identity.
  On resume, each is read back whole: a record that does not read (a half-written file of
  an older version, an edited one), and a record of another campaign, are moved to
  ``DIR/rejected/`` with a message and their runs redone — never counted. A folder whose
  records all belong to another campaign is refused whole. The records of drake_fdi 0.2.0
  (no identity) count when DIR's campaign.yaml is this config but for ``runs``; they are
  rewritten in the current schema.
"""

from __future__ import annotations

import contextlib
import json
import os
import re
import socket
import sys
import time
from dataclasses import dataclass, field, replace
from pathlib import Path

from drake_fdi._outputs import write_atomically
from drake_fdi.campaign.records import RunRecord

try:
    import fcntl
except ImportError:  # pragma: no cover - not POSIX
    fcntl = None

__all__ = ["LOCK", "REJECTED", "CampaignFolder", "Scan"]

LOCK = "campaign.lock"
REJECTED = "rejected"
_RECORD = re.compile(r"run-(\d{5,})\.json")
_TEMPORARY = re.compile(r"\..+\.\d+\.tmp")


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except (PermissionError, OverflowError):
        return True
    return True


def record_name(index: int) -> str:
    return f"run-{index:05d}.json"


@dataclass
class Scan:
    """What DIR/runs holds for a campaign.

    Args:
        ok: this campaign's completed runs, by index.
        failed: this campaign's failed runs, by index.
        rejected: (file name, reason) of the records moved to DIR/rejected/.
        converted: records of drake_fdi 0.2.0 rewritten in the current schema.
    """

    ok: dict = field(default_factory=dict)
    failed: dict = field(default_factory=dict)
    rejected: list = field(default_factory=list)
    converted: int = 0


class CampaignFolder:
    """The folder of one campaign (see the module docstring); a context manager that
    holds the lock.

    Args:
        path: the folder DIR (created).
        identity: the campaign's identity
            (:func:`~drake_fdi.campaign.config.campaign_identity`).
        flag: how errors name the folder (``--out``).
        notify: called with each one-line message (default: printed on stderr).
    """

    def __init__(self, path, identity: str, *, flag: str = "--out", notify=None):
        self.path = Path(path)
        self.runs = self.path / "runs"
        self.identity = identity
        self.flag = flag
        self.notify = notify or (lambda line: print(line, file=sys.stderr, flush=True))
        self._fd = None

    def _where(self) -> str:
        return f"{self.flag} {str(self.path)!r}"

    # --- the lock ---------------------------------------------------------------------

    def __enter__(self) -> CampaignFolder:
        self.lock()
        return self

    def __exit__(self, *exc) -> None:
        self.unlock()

    def lock(self) -> None:
        """Takes DIR's lock, or raises a one-line ValueError naming its holder."""
        try:
            self.runs.mkdir(parents=True, exist_ok=True)
        except OSError as e:
            raise ValueError(f"{self._where()} cannot be written: {e.strerror or e}") from None
        path = self.path / LOCK
        if fcntl is None:  # pragma: no cover - not POSIX: pid files only
            self._lock_without_flock(path)
            return
        for _ in range(10):
            try:
                fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
            except OSError as e:
                raise ValueError(f"{self._where()}: cannot create {LOCK}: {e.strerror}") from None
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except OSError:
                holder = _read_holder(fd)
                os.close(fd)
                raise ValueError(
                    f"{self._where()}: another campaign is writing here ({_describe(holder)}); "
                    f"wait for it to end, or use another {self.flag}"
                ) from None
            try:
                same = os.fstat(fd).st_ino == os.stat(path).st_ino
            except FileNotFoundError:
                same = False
            if same:
                break
            os.close(fd)  # the holder removed the file as we opened it: again
        else:  # pragma: no cover - a lock file replaced ten times in a row
            raise ValueError(f"{self._where()}: {LOCK} keeps changing; try again")
        self._fd = fd
        previous = _read_holder(fd)
        if previous:
            if "unreadable" in previous:
                self.unlock(remove=False)
                raise ValueError(
                    f"{self._where()}: {LOCK} is unreadable ({previous['unreadable']}): this "
                    "host cannot tell which campaign holds it, on which host, or whether it "
                    f"still runs; if none is writing here, remove {str(path)!r}"
                )
            if previous.get("host") != socket.gethostname():
                self.unlock(remove=False)
                raise ValueError(
                    f"{self._where()}: {LOCK} is held by {_describe(previous)}, on another "
                    f"host: this host cannot tell whether that campaign still runs; if it "
                    f"does not, remove {str(path)!r}"
                )
            self.notify(
                f"campaign: taking over the stale lock of {_describe(previous)}, which is gone"
            )
        self._write_holder()

    def _write_holder(self) -> None:
        holder = {
            "pid": os.getpid(),
            "host": socket.gethostname(),
            "started": time.strftime("%Y-%m-%dT%H:%M:%S"),
            "campaign": self.identity,
        }
        try:
            os.ftruncate(self._fd, 0)
            os.pwrite(self._fd, (json.dumps(holder) + "\n").encode(), 0)
            os.fsync(self._fd)
        except OSError as e:
            self.unlock()
            raise ValueError(f"{self._where()}: cannot write {LOCK}: {e.strerror or e}") from None

    def _lock_without_flock(self, path: Path) -> None:  # pragma: no cover - not POSIX
        if path.exists():
            holder = _read_holder_path(path)
            if holder and holder.get("host") == socket.gethostname() and _alive(holder["pid"]):
                raise ValueError(
                    f"{self._where()}: another campaign is writing here ({_describe(holder)}); "
                    f"wait for it to end, or use another {self.flag}"
                )
            path.unlink(missing_ok=True)
        self._fd = os.open(path, os.O_RDWR | os.O_CREAT | os.O_EXCL, 0o644)
        self._write_holder()

    def unlock(self, *, remove: bool = True) -> None:
        """Releases the lock (removing the lock file first, while still holding it).

        Args:
            remove: remove the lock file; False leaves it (and its holder's record) in
                place, as :meth:`lock` does when another host's campaign holds it.
        """
        if self._fd is None:
            return
        if remove:
            with contextlib.suppress(OSError):
                (self.path / LOCK).unlink()
        os.close(self._fd)
        self._fd = None

    # --- the records ------------------------------------------------------------------

    def scan(self, *, legacy_matches) -> Scan:
        """Reads DIR/runs (holding the lock): this campaign's records by index; moves the
        unreadable ones and those of another campaign to DIR/rejected/ (saying so).

        Args:
            legacy_matches: called without arguments when a record of drake_fdi 0.2.0 is
                found: True if DIR's campaign.yaml is this campaign's (ValueError if it
                cannot tell).

        Raises:
            ValueError: every record in DIR/runs belongs to another campaign.
        """
        self._remove_temporaries()
        result, foreign, corrupt, legacy, others = Scan(), [], [], [], set()
        matches = None
        for path in sorted(self.runs.glob("run-*.json")):
            m = _RECORD.fullmatch(path.name)
            if m is None or not path.is_file():
                continue
            try:
                record = RunRecord.from_json(path.read_bytes(), source=path.name)
                if record.index != int(m.group(1)):
                    raise ValueError(f"{path.name}: holds run {record.index}")
            except OSError as e:
                corrupt.append((path.name, f"cannot be read: {e.strerror or e}"))
                continue
            except ValueError as e:
                corrupt.append((path.name, str(e).removeprefix(f"{path.name}: ")))
                continue
            if record.campaign == "":  # drake_fdi 0.2.0 did not store the identity
                if matches is None:
                    matches = bool(legacy_matches())
                if not matches:
                    foreign.append((path.name, "a record of drake_fdi 0.2.0"))
                    others.add("drake_fdi 0.2.0's, whose campaign.yaml differs")
                    continue
                record = replace(record, campaign=self.identity)
                legacy.append(record)
            elif record.campaign != self.identity:
                foreign.append((path.name, f"a record of campaign {record.campaign}"))
                others.add(record.campaign)
                continue
            (result.ok if record.ok else result.failed)[record.index] = record
        if foreign and not (result.ok or result.failed):
            raise ValueError(
                f"{self._where()}: its runs/ hold {len(foreign)} run(s) of another campaign "
                f"({', '.join(sorted(others))}; this config is {self.identity}: they differ "
                f"in more than runs); use a new {self.flag}, or remove that folder to start "
                "over"
            )
        for record in legacy:
            self.write(record)
        result.converted = len(legacy)
        if result.converted:
            self.notify(
                f"campaign: {result.converted} record(s) of drake_fdi 0.2.0 rewritten in the "
                "current record schema"
            )
        for what, rejected in (
            ("record(s) of another campaign", foreign),
            ("unreadable record(s)", corrupt),
        ):
            if rejected:
                self._reject(rejected)
                listing = "; ".join(f"{name}: {reason}" for name, reason in rejected[:3])
                more = f"; and {len(rejected) - 3} more" if len(rejected) > 3 else ""
                self.notify(
                    f"campaign: {len(rejected)} {what} in runs/ moved to {REJECTED}/, not "
                    f"counted; their runs are redone ({listing}{more})"
                )
                result.rejected += rejected
        return result

    def _reject(self, rejected) -> None:
        target = self.path / REJECTED
        try:
            target.mkdir(exist_ok=True)
            for name, _ in rejected:
                destination = target / name
                k = 1
                while destination.exists():
                    destination = target / f"{name}.{k}"
                    k += 1
                os.replace(self.runs / name, destination)
        except OSError as e:
            raise ValueError(
                f"{self._where()}: cannot move a rejected record to {REJECTED}/: {e.strerror or e}"
            ) from None

    def _remove_temporaries(self) -> None:
        """Temporary files of writes cut short (a kill -9): none is anyone's now."""
        for folder in (self.runs, self.path):
            for path in folder.glob(".*.tmp"):
                if _TEMPORARY.fullmatch(path.name):
                    with contextlib.suppress(OSError):
                        path.unlink()

    def write(self, record: RunRecord) -> None:
        """Writes ``record`` atomically; a one-line ValueError if it cannot (a full disk:
        no temporary file is left).

        Args:
            record: the :class:`~drake_fdi.campaign.records.RunRecord`, written as JSON to
                ``DIR/runs/run-NNNNN.json`` of its index (replacing one there).
        """
        self.write_text(f"runs/{record_name(record.index)}", record.to_json())

    def write_text(self, name: str, text: str) -> None:
        """Writes DIR/``name`` atomically (ValueError naming it if it cannot).

        Args:
            name: the file's path relative to DIR (its folder must exist), e.g.
                ``"campaign.yaml"``.
            text: its whole content.
        """
        try:
            write_atomically(self.path / name, text)
        except OSError as e:
            raise ValueError(
                f"{self._where()}: cannot write {name}: {e.strerror or e} (the runs already "
                "written are kept: rerun the same command to resume)"
            ) from None

    def read(self, index: int) -> RunRecord:
        """The record of run ``index`` (written by this process or read by :meth:`scan`).

        Args:
            index: the run's index; a record that is missing, cannot be read or is not a
                valid record is a ValueError (naming the folder, or the record's file).
        """
        name = record_name(index)
        try:
            return RunRecord.from_json((self.runs / name).read_bytes(), source=name)
        except OSError as e:
            raise ValueError(
                f"{self._where()}: cannot read runs/{name}: {e.strerror or e}"
            ) from None


def _read_holder(fd) -> dict | None:
    """The holder the lock file records; None while it is empty (a holder that has not
    written it yet); ``{"unreadable": why}`` for content that is not a lock record."""
    try:
        data = os.pread(fd, 4096, 0)
    except OSError as e:
        return {"unreadable": f"cannot be read: {e.strerror or e}"}
    if not data.strip():
        return None
    try:
        holder = json.loads(data)
    except ValueError:
        return {"unreadable": "not JSON"}
    if not isinstance(holder, dict) or not isinstance(holder.get("host"), str):
        return {"unreadable": "not a lock record"}
    return holder


def _read_holder_path(path: Path) -> dict | None:  # pragma: no cover - not POSIX
    try:
        holder = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    return holder if isinstance(holder, dict) else None


def _describe(holder: dict | None) -> str:
    if not holder:
        return "a process that has not written its pid yet"
    if "unreadable" in holder:
        return f"its {LOCK} is unreadable: {holder['unreadable']}"
    campaign = f", campaign {holder['campaign']}" if holder.get("campaign") else ""
    return (
        f"pid {holder.get('pid', '?')} on {holder.get('host', '?')}, since "
        f"{holder.get('started', '?')}{campaign}"
    )
