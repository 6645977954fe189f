"""Output folders (issue 21, item 1): a run touches only what this program wrote."""

import errno
import hashlib
import json
import os
import signal
import subprocess
import sys
import textwrap

import pytest

from drake_fdi import _outputs
from drake_fdi._outputs import MANIFEST, OutputFolder, read_manifest


def run_into(folder, files, **options):
    """A run that writes ``files`` ({name: text}) into ``folder`` and commits."""
    out = OutputFolder(folder, flag="--out", **options)
    for name, text in files.items():
        out.file(name).write_text(text)
    return out.commit(command="test")


def contents(folder):
    return {p.name: p.read_text() for p in folder.iterdir() if p.is_file()}


def forged(entry):
    """``entry`` signed as this program signs its manifests."""
    entry = {"writer": "drake_fdi", "format": 2, **entry}
    entry["signature"] = _outputs._signature(entry)
    return json.dumps(entry)


def sha(text):
    return hashlib.sha256(text.encode()).hexdigest()


def test_a_rerun_replaces_its_own_files_and_removes_its_stale_ones(tmp_path):
    out = tmp_path / "out"
    assert run_into(out, {"a.txt": "1", "b.txt": "1"}) == ["a.txt", "b.txt"]
    manifest = read_manifest(out)
    assert manifest["complete"] is True and manifest["files"] == ["a.txt", "b.txt"]
    assert manifest["owned"] == {"a.txt": [sha("1")], "b.txt": [sha("1")]}
    assert manifest["command"] == "test"
    run_into(out, {"a.txt": "2"})
    assert sorted(contents(out)) == ["a.txt", MANIFEST] and contents(out)["a.txt"] == "2"


def test_a_stale_file_changed_since_is_kept(tmp_path):
    out = tmp_path / "out"
    run_into(out, {"a.txt": "1", "b.txt": "1"})
    (out / "b.txt").write_text("the user's edit")
    run_into(out, {"a.txt": "2"})
    assert contents(out)["b.txt"] == "the user's edit"
    assert read_manifest(out)["files"] == ["a.txt"]


def test_a_foreign_manifest_is_refused_and_nothing_is_touched(tmp_path):
    out = tmp_path / "mine"
    out.mkdir()
    (out / "notes.txt").write_text("mine")
    (out / MANIFEST).write_text(json.dumps({"files": ["notes.txt"], "author": "me"}))
    before = contents(out)
    with pytest.raises(
        ValueError,
        match=r"--out '.*mine': '.*manifest.json' was not written by drake-fdi \(its "
        r"signature does not check out\); remove it or choose another --out",
    ):
        OutputFolder(out, flag="--out")
    assert contents(out) == before


@pytest.mark.parametrize("name", ["../victim.txt", "{victim}", "sub/x.txt", "..", ""])
def test_a_signed_manifest_names_only_files_inside_the_folder(tmp_path, name):
    victim = tmp_path / "victim.txt"
    victim.write_text("keep me")
    out = tmp_path / "out"
    out.mkdir()
    name = name.format(victim=victim)
    (out / MANIFEST).write_text(
        forged({"complete": True, "files": [name], "owned": {name: [sha("keep me")]}})
    )
    assert read_manifest(out) is None
    with pytest.raises(ValueError, match="was not written by drake-fdi"):
        OutputFolder(out, flag="--out")
    assert victim.read_text() == "keep me"


def test_an_edited_manifest_is_not_trusted(tmp_path):
    out = tmp_path / "out"
    run_into(out, {"a.txt": "1"})
    entry = json.loads((out / MANIFEST).read_text())
    entry["owned"]["notes.txt"] = [sha("x")]
    (out / MANIFEST).write_text(json.dumps(entry))
    assert read_manifest(out) is None
    with pytest.raises(ValueError, match="was not written by drake-fdi"):
        OutputFolder(out)


def test_a_manifest_of_drake_fdi_0_3_is_replaced_but_not_trusted(tmp_path):
    out = tmp_path / "out"
    out.mkdir()
    (out / "notes.txt").write_text("mine")
    (out / MANIFEST).write_text(
        json.dumps({"files": ["notes.txt"], "completed": "2024-01-01T00:00:00", "command": "x"})
    )
    run_into(out, {"a.txt": "1"})
    assert contents(out)["notes.txt"] == "mine"
    assert read_manifest(out)["files"] == ["a.txt"]


def test_the_input_a_run_reads_is_never_removed(tmp_path):
    out = tmp_path / "out"
    run_into(out, {"log.npz": "the log", "joints.png": "png"})  # drake-fdi simulate
    run_into(out, {"model.json": "{}"}, inputs=[out / "log.npz"])  # identify DIR/log.npz
    assert contents(out)["log.npz"] == "the log"
    assert "joints.png" not in contents(out)
    assert read_manifest(out)["files"] == ["model.json"]  # the log is no longer its own
    run_into(out, {"model.json": "{}"})
    assert contents(out)["log.npz"] == "the log"


@pytest.mark.parametrize("link", ["same", "symlink", "hardlink", "relative"])
def test_an_output_named_like_an_input_is_refused_before_the_run(tmp_path, link, monkeypatch):
    out = tmp_path / "out"
    out.mkdir()
    source = tmp_path / "log.npz"
    source.write_text("the log")
    target = out / "analysis.npz"
    if link == "same":
        source = target
        source.write_text("the log")
    elif link == "symlink":
        target.symlink_to(source)
    elif link == "hardlink":
        os.link(source, target)
    else:
        source = target
        source.write_text("the log")
        monkeypatch.chdir(out)
        source = "analysis.npz"
    message = r"--out '.*out': the output analysis.npz would overwrite the input '.*'"
    with pytest.raises(ValueError, match=message + "; choose another --out"):
        OutputFolder(out, flag="--out", inputs=[source], outputs=["analysis.npz"])
    folder = OutputFolder(out, flag="--out", inputs=[source])
    with pytest.raises(ValueError, match=message):
        folder.file("analysis.npz")
    folder.discard()
    assert (tmp_path / "out" / "analysis.npz").read_text() == "the log"
    assert not [p for p in out.iterdir() if p.name.startswith(".drake-fdi")]


def test_the_manifest_as_an_input_is_refused(tmp_path):
    out = tmp_path / "out"
    run_into(out, {"a.txt": "1"})
    with pytest.raises(ValueError, match="the output manifest.json would overwrite the input"):
        OutputFolder(out, inputs=[out / MANIFEST])


@pytest.mark.parametrize("name", ["../x.txt", "sub/x.txt", MANIFEST, ".drake-fdi-x", ""])
def test_output_names_are_plain_file_names(tmp_path, name):
    folder = OutputFolder(tmp_path / "out", flag="--out")
    with pytest.raises(ValueError, match=r"output name .* is not a plain file name"):
        folder.file(name)
    folder.discard()


def test_a_record_may_not_overwrite_the_manifests_own_keys(tmp_path):
    folder = OutputFolder(tmp_path / "out")
    with pytest.raises(ValueError, match=r"record: the manifest's own keys \['files'\]"):
        folder.commit(files=["x"])
    folder.discard()


def test_a_folder_where_an_output_goes_is_refused_before_any_rename(tmp_path):
    out = tmp_path / "out"
    run_into(out, {"b.txt": "1"})
    (out / "a.txt").mkdir()
    before = contents_names = sorted(p.name for p in out.iterdir())
    folder = OutputFolder(out, flag="--out")
    folder.file("a.txt").write_text("2")
    folder.file("b.txt").write_text("2")
    with pytest.raises(ValueError, match=r"cannot write a.txt: '.*a.txt' is a folder"):
        folder.commit()
    assert sorted(p.name for p in out.iterdir()) == before == contents_names
    assert (out / "b.txt").read_text() == "1" and read_manifest(out)["files"] == ["b.txt"]


class Killed(BaseException):
    """Stands for kill -9: nothing after it runs in the committing process."""


@pytest.mark.parametrize("renames_done", [0, 1, 2, 3, 4])  # of 5: interim, 3 files, final
def test_a_commit_killed_between_renames_never_vouches_for_a_mix(
    tmp_path, monkeypatch, renames_done
):
    out = tmp_path / "out"
    run_into(out, {"a.txt": "old", "b.txt": "old", "stale.txt": "old"})
    folder = OutputFolder(out)
    for name in ("a.txt", "b.txt", "c.txt"):
        folder.file(name).write_text("new")
    calls = []
    real_replace = os.replace

    def replace(src, dst):
        if len(calls) == renames_done:
            raise Killed
        calls.append(dst)
        real_replace(src, dst)

    monkeypatch.setattr(_outputs.os, "replace", replace)
    with pytest.raises(Killed):
        folder.commit()
    monkeypatch.undo()
    manifest = read_manifest(out)
    files = {n: t for n, t in contents(out).items() if n != MANIFEST and not n.startswith(".")}
    if manifest["complete"]:  # before the interim manifest, or after the final one
        assert sorted(files) == manifest["files"]
        assert len({files[n] for n in manifest["files"]}) == 1  # one run's files
    else:
        assert manifest["files"] == []
    run_into(out, {"d.txt": "next"})  # the next run cleans up after the killed one
    assert sorted(p.name for p in out.iterdir() if not p.name.startswith(".")) == [
        "d.txt",
        MANIFEST,
    ]


@pytest.mark.sim
def test_a_commit_killed_by_sigkill_leaves_an_incomplete_manifest(tmp_path):
    out = tmp_path / "out"
    run_into(out, {"a.txt": "old", "stale.txt": "old"})
    script = textwrap.dedent(
        f"""
        import os, signal
        from drake_fdi import _outputs
        folder = _outputs.OutputFolder({str(out)!r})
        for name in ("a.txt", "b.txt"):
            folder.file(name).write_text("new")
        real, count = os.replace, []
        def replace(src, dst):
            if len(count) == 2:  # the interim manifest and a.txt are in place
                os.kill(os.getpid(), signal.SIGKILL)
            count.append(dst)
            real(src, dst)
        _outputs.os.replace = replace
        folder.commit()
        """
    )
    run = subprocess.run([sys.executable, "-c", script], capture_output=True, timeout=60)
    assert run.returncode == -signal.SIGKILL, run.stderr
    manifest = read_manifest(out)
    assert manifest["complete"] is False and manifest["files"] == []
    assert sorted(manifest["owned"]) == ["a.txt", "b.txt", "stale.txt"]
    assert [p for p in out.iterdir() if p.name.startswith(".drake-fdi-staging-")]
    run_into(out, {"c.txt": "next"})
    assert sorted(p.name for p in out.iterdir()) == ["c.txt", MANIFEST]  # staging gone too


def test_a_full_disk_while_writing_leaves_no_temporary_file(tmp_path):
    out = tmp_path / "out"
    run_into(out, {"a.txt": "1"})
    before = contents(out)
    with pytest.raises(ValueError) as error, OutputFolder(out, flag="--out") as folder:
        folder.file("log.npz").write_text("half a log")  # then the disk is full
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
    assert str(error.value) == (
        f"--out {str(out)!r}: cannot write the run's files: No space left on device "
        "(nothing was written; the folder is as it was)"
    )
    assert contents(out) == before
    assert sorted(p.name for p in out.iterdir()) == ["a.txt", MANIFEST]


def test_a_full_disk_while_writing_the_manifest_leaves_the_folder_as_it_was(tmp_path, monkeypatch):
    out = tmp_path / "out"
    run_into(out, {"a.txt": "1"})
    before = contents(out)
    folder = OutputFolder(out, flag="--out")
    folder.file("a.txt").write_text("2")

    def full(fd):
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    monkeypatch.setattr(_outputs.os, "fsync", full)
    with pytest.raises(
        ValueError,
        match=r"--out '.*out': cannot write a.txt: No space left on device \(nothing was "
        r"written; the folder is as it was\)",
    ):
        folder.commit()
    assert contents(out) == before
    assert sorted(p.name for p in out.iterdir()) == ["a.txt", MANIFEST]


def test_an_oserror_on_another_file_is_not_blamed_on_the_folder(tmp_path):
    with pytest.raises(OSError, match="elsewhere"), OutputFolder(tmp_path / "out"):
        raise OSError(errno.ENOSPC, "elsewhere", str(tmp_path / "input.npz"))
    assert not (tmp_path / "out").exists()  # the run made it, and left nothing in it


def dead_pid():
    pid = 4_000_000
    while True:
        try:
            os.kill(pid, 0)
        except ProcessLookupError:
            return pid
        except PermissionError:
            pass
        pid += 1


def test_stale_staging_folders_of_dead_runs_go_and_nothing_else(tmp_path):
    import socket

    out = tmp_path / "out"
    out.mkdir()
    dead = out / f".drake-fdi-staging-{dead_pid()}-abc"
    dead.mkdir()
    (dead / ".drake-fdi-stage").write_text(f"{socket.gethostname()}\n{dead_pid()}\n")
    (dead / "log.npz").write_text("half")
    alive = out / f".drake-fdi-staging-{os.getpid()}-def"
    alive.mkdir()
    (alive / ".drake-fdi-stage").write_text(f"{socket.gethostname()}\n{os.getpid()}\n")
    foreign = out / f".drake-fdi-staging-{dead_pid()}-user"  # no marker: not ours
    foreign.mkdir()
    run_into(out, {"a.txt": "1"})
    assert not dead.exists() and alive.is_dir() and foreign.is_dir()


# --- the commands' output folders ----------------------------------------------------


def simulate_into(folder):
    """DIR as ``drake-fdi simulate`` leaves it: log.npz and a figure, in its manifest."""
    import numpy as np
    from synthetic_logs import arm_log, write_npz

    out = OutputFolder(folder, flag="--out")
    write_npz(out.file("log.npz"), *arm_log(duration=6.0))
    out.file("joints.png").write_bytes(b"png")
    out.commit(command="drake-fdi simulate")
    return np.load(folder / "log.npz")["q"]


def test_identify_into_the_folder_of_its_log_keeps_the_log(tmp_path, capsys):
    import numpy as np

    from drake_fdi.cli import main

    q = simulate_into(tmp_path / "run")
    log = tmp_path / "run" / "log.npz"
    assert main(["identify", str(log), "--out", str(tmp_path / "run")]) == 0, capsys.readouterr()
    np.testing.assert_array_equal(np.load(log)["q"], q)  # still there, unchanged
    assert read_manifest(tmp_path / "run")["files"] == [
        "identification.json",
        "identification.png",
        "model.json",
    ]
    assert not (tmp_path / "run" / "joints.png").exists()  # the earlier run's own file


def test_analyze_refuses_to_overwrite_its_input_before_running(tmp_path, capsys):
    from drake_fdi.cli import main

    simulate_into(tmp_path / "run")
    log = tmp_path / "run" / "analysis.npz"
    os.replace(tmp_path / "run" / "log.npz", log)
    before = log.read_bytes()
    assert main(["analyze", str(log), "--out", str(tmp_path / "run")]) == 2
    err = capsys.readouterr().err
    assert err == (
        f"drake-fdi: error: --out {str(tmp_path / 'run')!r}: the output analysis.npz would "
        f"overwrite the input {str(log)!r}; choose another --out\n"
    )
    assert log.read_bytes() == before


def test_a_full_disk_in_a_command_is_one_line_and_leaves_nothing(tmp_path, capsys, monkeypatch):
    from drake_fdi.cli import main
    from drake_fdi.model import EnergyModel

    simulate_into(tmp_path / "run")
    before = sorted(p.name for p in (tmp_path / "run").iterdir())

    def full(self, path):
        with open(path, "w") as f:
            f.write("{")
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    monkeypatch.setattr(EnergyModel, "save", full)
    out = tmp_path / "model"
    assert main(["identify", str(tmp_path / "run" / "log.npz"), "--out", str(out)]) == 2
    assert capsys.readouterr().err == (
        f"drake-fdi: error: --out {str(out)!r}: cannot write the run's files: No space left "
        "on device (nothing was written; the folder is as it was)\n"
    )
    assert not out.exists()  # the command made it: gone with the failed run
    assert sorted(p.name for p in (tmp_path / "run").iterdir()) == before


@pytest.mark.sim  # not a simulation: a Python in an ASCII locale
def test_text_is_utf8_whatever_the_locale(tmp_path):
    """What the package writes is UTF-8 and what it reads is read as UTF-8, also where
    the locale's encoding is another (here ASCII: LC_ALL=C without UTF-8 mode)."""
    text = "# σ ≤ th₁, Δr — café\nwindow: 1.0\n"
    (tmp_path / "given.yaml").write_bytes(text.encode("utf-8"))
    script = textwrap.dedent(
        """
        import locale, sys
        from pathlib import Path
        from drake_fdi._outputs import write_atomically
        from drake_fdi._yaml import read_text
        assert locale.getpreferredencoding(False) != "UTF-8", locale.getpreferredencoding()
        folder = Path(sys.argv[1])
        text = read_text(folder / "given.yaml", "config")
        write_atomically(folder / "written.yaml", text)
        """
    )
    env = dict(os.environ, LC_ALL="C", PYTHONUTF8="0", PYTHONCOERCECLOCALE="0")
    done = subprocess.run(
        [sys.executable, "-c", script, str(tmp_path)], env=env, capture_output=True, text=True
    )
    assert done.returncode == 0, done.stderr
    assert (tmp_path / "written.yaml").read_bytes() == text.encode("utf-8")


def test_a_failed_run_leaves_a_folder_it_did_not_make_in_place(tmp_path):
    """An existing folder (empty or not) stays after a failed run; one the run made goes."""
    (tmp_path / "mine").mkdir()
    with pytest.raises(RuntimeError), OutputFolder(tmp_path / "mine"):
        raise RuntimeError("the run failed")
    assert (tmp_path / "mine").is_dir() and list((tmp_path / "mine").iterdir()) == []
    with pytest.raises(RuntimeError), OutputFolder(tmp_path / "new" / "deeper"):
        raise RuntimeError("the run failed")
    assert not (tmp_path / "new" / "deeper").exists()
