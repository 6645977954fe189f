"""A run's output files, published together or not at all (pure Python).

A run touches its output folder DIR only in what this program wrote there:

- **Staging.** The run writes its files into a staging folder inside DIR
  (``DIR/.drake-fdi-staging-<pid>-<random>/``, holding a marker file with the writer's
  host and pid), on DIR's filesystem, so that a rename moves each file in.
- **The manifest** ``DIR/manifest.json`` lists the files a run wrote, each with the
  SHA-256 digest of its content, beside ``"writer": "drake_fdi"`` and a keyed hash
  (HMAC-SHA256) of all of that. A manifest is trusted only when its hash checks out: a
  user's own ``manifest.json``, another tool's, an edited one or one of drake_fdi 0.3.0
  vouches for nothing, and no file of DIR is removed on its word. The key is in this
  file, not secret: the hash tells this program's manifests from any other file, it is
  no defence against someone set on forging one (who could delete DIR's files directly
  anyway). What even a forged manifest can make a run remove is bounded: plain names
  inside DIR (no path separator, no ``..``, not absolute), regular files (not symbolic
  links) whose content still has the recorded digest — byte-identical copies of what
  this program wrote — and never an input.
- **Inputs** (``inputs=``): a file the run reads is never removed or overwritten. An
  output named like one (the same path, a symbolic link to it or a hard link of it) is
  refused before the run when the caller names its outputs (``outputs=``), and
  otherwise when :meth:`OutputFolder.file` is asked for it; a file the earlier manifest
  lists that is an input is kept.
- **The commit**, once the run is complete:

  1. both manifests below are written (and fsynced) in the staging folder, the staged
     files fsynced: a full disk fails here, with DIR untouched;
  2. an *interim* manifest (``"complete": false``, no ``files``, both runs' files under
     ``owned``) replaces DIR/manifest.json by a rename: from here until step 4 no
     manifest vouches for a set of files;
  3. the earlier run's files that this run does not write are removed (only as above),
     and the staged files are renamed into DIR one by one;
  4. the final manifest (``"complete": true``) replaces the interim one by a rename, and
     DIR is fsynced;
  5. the staging folder is removed.

  The window that remains: during steps 2–4 (renames only, milliseconds) DIR holds
  files of both runs, and its manifest says so. A run killed there (kill -9, power
  loss) leaves that mix with the interim manifest; the next run into DIR removes what
  the interim manifest lists and it does not write. A reader that trusts DIR when
  :func:`read_manifest` returns a complete manifest never sees a mix. A filesystem
  without atomic renames (some network filesystems) gives less.
- Two runs committing into one DIR take turns (an exclusive ``flock`` on DIR, where
  the platform has it); the later one's files remain.
- **Failures.** A run that fails, or is killed before its commit, leaves DIR as it was (a
  killed one leaves its staging folder, which a later run removes once the pid that
  made it on this host is gone). A write that fails for lack of space (a full disk,
  a quota, a file too large) or a read-only filesystem, inside ``with OutputFolder(...)``
  or in :meth:`~OutputFolder.commit`, raises a one-line ValueError naming DIR and the
  file, after removing the staged files.
"""

from __future__ import annotations

import contextlib
import errno
import hashlib
import hmac
import json
import os
import shutil
import socket
import stat
import tempfile
import time
from pathlib import Path

__all__ = ["MANIFEST", "OutputFolder", "read_manifest", "write_atomically"]

MANIFEST = "manifest.json"
WRITER = "drake_fdi"
FORMAT = 2
_STAGING = ".drake-fdi-staging-"
_STAGE_MARKER = ".drake-fdi-stage"
_RESERVED = ".drake-fdi-"
_KEY = b"drake_fdi output manifest, format 2"
_MANIFEST_KEYS = {"writer", "format", "complete", "files", "owned", "completed", "signature"}
#: Write errors that mean "this folder cannot take the run's files" (not a bug).
_NO_ROOM = {errno.ENOSPC, errno.EDQUOT, errno.EFBIG, errno.EROFS}

try:
    import fcntl
except ImportError:  # pragma: no cover - not POSIX
    fcntl = None


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def _plain_name(name) -> bool:
    """A file name inside a folder: no separator, not '.', '..', absolute or reserved."""
    return (
        isinstance(name, str)
        and name not in ("", ".", "..", MANIFEST)
        and "/" not in name
        and "\\" not in name
        and "\0" not in name
        and not name.startswith(_RESERVED)
        and Path(name).name == name
        and not os.path.isabs(name)
    )


def _signature(entry: dict) -> str:
    body = {k: v for k, v in entry.items() if k != "signature"}
    text = json.dumps(body, sort_keys=True, separators=(",", ":"), default=str)
    return "hmac-sha256:" + hmac.new(_KEY, text.encode(), hashlib.sha256).hexdigest()


def _sha256(path: Path) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            digest.update(chunk)
    return digest.hexdigest()


def read_manifest(folder) -> dict | None:
    """``folder``'s manifest if this program wrote it (see the module docstring), else None.

    The result's ``"complete"`` is False while a commit is under way, or after one was
    killed between its renames: the folder then holds files of two runs.
    """
    try:
        entry = json.loads((Path(folder) / MANIFEST).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    if not isinstance(entry, dict) or entry.get("writer") != WRITER:
        return None
    if entry.get("format") != FORMAT or not isinstance(entry.get("signature"), str):
        return None
    if not hmac.compare_digest(entry["signature"], _signature(entry)):
        return None
    owned, files = entry.get("owned"), entry.get("files")
    if not isinstance(owned, dict) or not isinstance(files, list):
        return None
    if not all(_plain_name(n) and isinstance(d, list) for n, d in owned.items()):
        return None
    if not all(n in owned for n in files) or not isinstance(entry.get("complete"), bool):
        return None
    return entry


def _legacy_manifest(path: Path) -> bool:
    """Whether ``path`` is a manifest of drake_fdi 0.3.0 (unsigned: replaced, not trusted)."""
    try:
        entry = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return False
    return (
        isinstance(entry, dict)
        and {"files", "completed"} <= set(entry) <= {"files", "completed", "command"}
        and isinstance(entry["files"], list)
        and all(isinstance(n, str) for n in entry["files"])
        and isinstance(entry["completed"], str)
    )


def _identity(path: Path):
    try:
        st = os.stat(path)
    except OSError:
        return None
    return (st.st_dev, st.st_ino)


class OutputFolder:
    """The output folder of one run (see the module docstring).

    Args:
        path: the folder DIR; created if missing.
        flag: how the caller names it in errors (e.g. ``"--out"``).
        inputs: the files the run reads: never removed or overwritten.
        outputs: the names of the files the run will write, if known: checked now
            against ``inputs`` (an output may not replace an input).

    Raises:
        ValueError: ``path`` is empty, is a file, lies under a file, or cannot be created
            or written; an output would replace an input — before the run spends any
            time.
    """

    def __init__(self, path, *, flag: str = "out", inputs=(), outputs=()):
        if str(path) == "":
            raise ValueError(f"{flag} must name a folder, got ''")
        self.path = Path(path)
        self.flag = flag
        self._inputs = [Path(p) for p in inputs]
        self._input_paths = {p.resolve() for p in self._inputs}
        self._input_ids = {i for i in map(_identity, self._inputs) if i is not None}
        if self.path.exists() and not self.path.is_dir():
            raise ValueError(f"{flag} {str(self.path)!r} exists and is not a folder")
        for name in outputs:
            self._check_output(name)
        self._check_manifest_place()
        self._created = not self.path.exists()  # a folder this run made, removed if unused
        try:
            self.path.mkdir(parents=True, exist_ok=True)
            self.stage = Path(tempfile.mkdtemp(prefix=f"{_STAGING}{os.getpid()}-", dir=self.path))
            (self.stage / _STAGE_MARKER).write_text(
                f"{socket.gethostname()}\n{os.getpid()}\n", encoding="utf-8"
            )
        except OSError as e:
            if getattr(self, "stage", None) is not None:
                shutil.rmtree(self.stage, ignore_errors=True)
            raise ValueError(
                f"{flag} {str(self.path)!r} cannot be written: {e.strerror or e}"
            ) from None

    def _where(self) -> str:
        return f"{self.flag} {str(self.path)!r}"

    def _check_output(self, name, *, manifest: bool = False) -> None:
        if not (manifest or _plain_name(name)):
            raise ValueError(
                f"{self._where()}: output name {name!r} is not a plain file name (no "
                f"folders, not {MANIFEST}, not starting with {_RESERVED!r})"
            )
        target = self.path / name
        if target.resolve() in self._input_paths or (
            _identity(target) is not None and _identity(target) in self._input_ids
        ):
            raise ValueError(
                f"{self._where()}: the output {name} would overwrite the input "
                f"{str(target)!r}; choose another {self.flag}"
            )

    def _check_manifest_place(self) -> None:
        """ValueError unless DIR/manifest.json is absent or this program's to replace."""
        self._check_output(MANIFEST, manifest=True)
        manifest = self.path / MANIFEST
        if not os.path.lexists(manifest):
            return
        if manifest.is_symlink() or not manifest.is_file():
            raise ValueError(
                f"{self._where()}: {str(manifest)!r} is not a regular file; remove it or "
                f"choose another {self.flag}"
            )
        if read_manifest(self.path) is None and not _legacy_manifest(manifest):
            raise ValueError(
                f"{self._where()}: {str(manifest)!r} was not written by drake-fdi (its "
                f"signature does not check out); remove it or choose another {self.flag}"
            )

    def file(self, name: str) -> Path:
        """Where the run writes its file ``name`` (in the staging folder).

        Raises:
            ValueError: ``name`` is not a plain file name, or DIR/``name`` is an input.
        """
        self._check_output(name)
        return self.stage / name

    def commit(self, **record) -> list[str]:
        """Publishes the staged files into the folder; returns their names.

        Args:
            record: extra plain data for the manifest (e.g. ``command=`` the command line).

        Raises:
            ValueError: a staged file would replace an input or a folder, or the
                manifests cannot be written (the folder is left as it was), or a rename
                failed (the message says what the folder then holds).
        """
        reserved = sorted(set(record) & _MANIFEST_KEYS)
        if reserved:
            raise ValueError(f"record: the manifest's own keys {reserved} cannot be given")
        names = sorted(
            p.name for p in self.stage.iterdir() if p.is_file() and p.name != _STAGE_MARKER
        )
        try:
            for name in names:
                self._check_output(name)
                if (self.path / name).is_dir():
                    raise ValueError(
                        f"{self._where()}: cannot write {name}: {str(self.path / name)!r} "
                        "is a folder"
                    )
        except ValueError:
            self.discard()
            raise
        with self._locked():
            try:
                self._check_manifest_place()  # again: another program may have come by
            except ValueError:
                self.discard()
                raise
            return self._commit(names, record)

    def _commit(self, names, record) -> list[str]:
        previous = read_manifest(self.path)
        old = previous["owned"] if previous is not None else {}
        current = MANIFEST
        try:
            new = {}
            for current in names:
                _fsync(self.stage / current)
                new[current] = [_sha256(self.stage / current)]
            current = MANIFEST
            owned = {n: sorted({*old.get(n, []), *new.get(n, [])}) for n in {*old, *new}}
            interim = self._write_manifest("interim", complete=False, files=[], owned=owned)
            final = self._write_manifest(
                "final",
                complete=True,
                files=names,
                owned=new,
                completed=time.strftime("%Y-%m-%dT%H:%M:%S"),
                **record,
            )
        except OSError as e:
            self.discard()
            raise self._cannot_write(e, current) from None
        manifest = self.path / MANIFEST
        moved = []
        try:
            os.replace(interim, manifest)
            for name in sorted(set(old) - set(new)):
                self._remove_owned(name, old[name])
            for name in names:
                os.replace(self.stage / name, self.path / name)
                moved.append(name)
            os.replace(final, manifest)
            _fsync_folder(self.path)
        except OSError as e:
            self.discard()
            raise ValueError(
                f"{self._where()}: the commit failed after {len(moved)} of {len(names)} "
                f"files ({e.strerror or e}): the folder holds files of two runs and its "
                f"{MANIFEST} says so (complete: false); run again"
            ) from None
        shutil.rmtree(self.stage, ignore_errors=True)
        self._remove_stale()
        return names

    def _write_manifest(self, kind, **fields) -> Path:
        entry = {"writer": WRITER, "format": FORMAT, **fields}
        entry["signature"] = _signature(entry)
        path = self.stage / f"{_RESERVED}{kind}-{MANIFEST}"
        with open(path, "w", encoding="utf-8") as f:
            f.write(json.dumps(entry, indent=2, default=str) + "\n")
            f.flush()
            os.fsync(f.fileno())
        return path

    def _remove_owned(self, name: str, digests) -> None:
        """Removes DIR/name if it is still the regular file this program wrote."""
        path = self.path / name
        try:
            st = os.lstat(path)
        except OSError:
            return
        if not stat.S_ISREG(st.st_mode) or (st.st_dev, st.st_ino) in self._input_ids:
            return
        if path.resolve() in self._input_paths:
            return
        try:
            if _sha256(path) in digests:
                path.unlink()
        except OSError:
            pass  # unreadable or already gone: not ours to insist on

    def discard(self) -> None:
        """Drops the staged files; the folder stays as it was (a folder this run created
        goes again while it is empty)."""
        shutil.rmtree(self.stage, ignore_errors=True)
        if self._created:
            with contextlib.suppress(OSError):  # not empty: something else wrote there
                self.path.rmdir()

    def _cannot_write(self, error: OSError, name: str | None = None) -> ValueError:
        name = name or (Path(error.filename).name if error.filename else "the run's files")
        return ValueError(
            f"{self._where()}: cannot write {name}: {error.strerror or error} (nothing "
            "was written; the folder is as it was)"
        )

    @contextlib.contextmanager
    def _locked(self):
        if fcntl is None:
            yield
            return
        fd = os.open(self.path, os.O_RDONLY)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX)
            yield
        finally:
            os.close(fd)

    def _remove_stale(self) -> None:
        host = socket.gethostname()
        for stage in self.path.glob(f"{_STAGING}*"):
            try:
                marker_host, pid = (stage / _STAGE_MARKER).read_text(encoding="utf-8").split()
                pid = int(pid)
            except (OSError, ValueError):
                continue  # not a staging folder of this program: not ours to remove
            if marker_host == host and not _alive(pid):
                shutil.rmtree(stage, ignore_errors=True)

    def __enter__(self) -> OutputFolder:
        return self

    def __exit__(self, kind, value, traceback) -> None:
        if kind is not None:
            self.discard()
            if self._is_write_failure(value):
                raise self._cannot_write(value) from None

    def _is_write_failure(self, error) -> bool:
        """An OSError for lack of room in (or a read-only) DIR, not on some other file."""
        if not isinstance(error, OSError) or error.errno not in _NO_ROOM:
            return False
        if not error.filename:
            return True  # numpy's and matplotlib's writers do not say which file
        inside = Path(os.path.abspath(os.fsdecode(error.filename)))
        return inside.is_relative_to(Path(os.path.abspath(self.path)))


def write_atomically(path, text: str) -> None:
    """Writes ``text`` to ``path`` whole or not at all: into a temporary file beside it
    (``.NAME.PID.tmp``), flushed to disk, then renamed over ``path``. A reader, or a run
    killed at any instant, sees the old file or the new one, never a part. If the write
    fails (a full disk), the temporary file is removed and the OSError raised."""
    path = Path(path)
    temporary = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        with open(temporary, "w", encoding="utf-8") as f:
            f.write(text)
            f.flush()
            os.fsync(f.fileno())
        os.replace(temporary, path)
    except BaseException:
        with contextlib.suppress(OSError):
            temporary.unlink()
        raise


def _fsync(path: Path) -> None:
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def _fsync_folder(path: Path) -> None:
    with contextlib.suppress(OSError):  # not every filesystem syncs a folder
        _fsync(path)
