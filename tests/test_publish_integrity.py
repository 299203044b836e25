"""Publishing keeps to its own destination and its own files, and its durability protocol.

Recovery finishes only the destination's own interrupted publications (never a sibling's whose
name starts alike, whatever characters the name holds); a second way to the same folder (a
symlink) meets the same lock; a manifest or journal entry outside the destination is refused,
never followed; a damaged journal stops with a message naming it and the way out, which works;
a same-size corruption is found by content; the order of writes, fsyncs and renames is the one
the README states. The pipeline itself is never run here.
"""

from __future__ import annotations

import json
import os
import re
import shutil
from pathlib import Path

import pytest

from servelib import cli, io
from test_faults import FOREIGN, NEW, NEW2, OLD, _files, _publish, _recover, _setup, _state

OTHER_OLD = {"results.json": b'{"set": "sibling old"}\n', "figures/s.png": b"sibling" * 30}
OTHER_NEW = {"results.json": b'{"set": "sibling new"}\n', "figures/s.png": b"SIBLING" * 40,
             "tables/s.csv": b"s,1\n"}


class Killed(BaseException):
    """Stands for a SIGKILL: the run stops at a step and its process does no recovery."""


def _leave_journal(monkeypatch, dest: Path, content: dict, step: str = "rename:1") -> None:
    """Publish ``content`` into ``dest`` and stop at ``step`` as a killed run would: the journal
    and the staging folder stay behind for the next run."""
    def hook(s):
        if s == step:
            raise Killed(s)

    with monkeypatch.context() as m:
        m.setattr(io, "HOOK", hook)
        m.setattr(io, "rollback_or_forward", lambda d, s: None)  # a killed process rolls nothing back
        with pytest.raises(Killed):
            _publish(dest, content)
    stages = [p for p in dest.parent.iterdir() if p.name.startswith(io.STAGE_PREFIX)]
    assert [p for p in stages if (p / io.JOURNAL).exists()], "no journal was left"


def _stages_of(parent: Path) -> list[str]:
    return sorted(p.name for p in parent.iterdir() if p.name.startswith(io.STAGE_PREFIX))


# ---------------------------------------------------------------------------------------------
# 1. recovery finishes the destination's own publications only


@pytest.mark.parametrize("name, sibling", [("o", "o-2"), ("r", "r-rec")])
def test_recovery_leaves_a_siblings_interrupted_publication_alone(tmp_path, monkeypatch, name, sibling):
    """``o`` and ``o-2`` (``--out r --recordings r-rec``): the run into ``o`` must neither roll
    back ``o-2``'s publication into ``o`` (which gave ``o`` the sibling's manifest) nor remove its
    journal; ``o-2``'s own next run does."""
    dest, other = tmp_path / name, tmp_path / sibling
    _publish(dest, OLD)
    _publish(other, OTHER_OLD)
    _leave_journal(monkeypatch, other, OTHER_NEW)
    pending = _stages_of(tmp_path)

    _publish(dest, NEW)
    st = io.verify_set(dest)
    assert st.complete, st.problems
    assert _files(dest) == NEW and st.manifest["set"] == {"set": "test"}
    assert _stages_of(tmp_path) == pending, "the sibling's staging folder was touched"
    assert io.pending_stages(dest) == [] and io.pending_stages(other) == [tmp_path / s for s in pending]

    assert "rolled back" in _recover(other)
    assert io.verify_set(other).complete and _files(other) == OTHER_OLD
    assert _stages_of(tmp_path) == []


@pytest.mark.parametrize("name", ["run[1]", "a*b?", "x-1-deadbeef"])
def test_a_folder_named_with_glob_characters_is_recovered(tmp_path, monkeypatch, name):
    dest = _setup(tmp_path / "p")
    dest = dest.rename(dest.parent / name)
    _leave_journal(monkeypatch, dest, NEW)
    assert io.pending_stages(dest), "its own staging folder is not found"
    assert not io.verify_set(dest).complete
    assert "rolled back an interrupted publication" in _recover(dest)
    assert _state(dest) == "old" and _stages_of(dest.parent) == []
    _publish(dest, NEW2)
    assert io.verify_set(dest).complete and _stages_of(dest.parent) == []


def test_a_nested_folder_of_the_same_name_is_not_mistaken_for_the_destination(tmp_path, monkeypatch):
    """``D/D``'s staging folders sit in ``D``, where a destination that is a mount point keeps its
    own: the name records which is which."""
    outer = tmp_path / "D"
    inner = outer / "D"
    _publish(outer, OTHER_OLD)
    _publish(inner, OLD)
    _leave_journal(monkeypatch, inner, NEW)
    assert io.pending_stages(outer) == [] and len(io.pending_stages(inner)) == 1
    assert "rolled back" in _recover(inner)
    assert _files(inner) == OLD


# ---------------------------------------------------------------------------------------------
# 2. the lock holds for the real folder


def test_a_second_run_through_a_symlink_is_refused_by_the_lock(tmp_path):
    real = _setup(tmp_path)
    (tmp_path / "link").symlink_to(real)
    (tmp_path / "alias").symlink_to(tmp_path)  # a symlink on the way, not at the end
    with io.DestinationLock(real, "--out"):
        for other in (tmp_path / "link", tmp_path / "alias" / real.name):
            with pytest.raises(io.LockedError, match=re.escape(f"--out {real} (reached as {other}) is being "
                                                               "written by another servelib reproduce")):
                io.Publisher(other, "--out").open()
    _publish(tmp_path / "link", NEW)  # the lock released: through the link into the real folder
    assert (tmp_path / "link").is_symlink() and _state(real) == "new"
    assert _stages_of(tmp_path) == [] and not list(tmp_path.glob(".servelib-*.lock"))


# ---------------------------------------------------------------------------------------------
# 3. entries outside the destination are refused


def _add_manifest_entry(dest: Path, entry: str, target: Path) -> None:
    m = json.loads((dest / io.MANIFEST).read_text())
    m["files"][entry] = {"size": target.stat().st_size, "sha256": io.sha256_file(target)}
    (dest / io.MANIFEST).write_bytes(io.manifest_bytes(m))


@pytest.mark.parametrize("how", ["dotdot", "absolute", "symlinked folder"])
def test_a_manifest_entry_outside_the_destination_is_refused(tmp_path, how):
    dest = _setup(tmp_path)
    victim = tmp_path / "victim.txt"
    victim.write_bytes(b"not servelib's\n")
    entry = {"dotdot": "../victim.txt", "absolute": str(victim), "symlinked folder": "out/victim.txt"}[how]
    if how == "symlinked folder":
        (dest / "out").symlink_to(tmp_path)
    _add_manifest_entry(dest, entry, victim)
    before = _files(dest)
    manifest = dest / io.MANIFEST
    with pytest.raises(io.DamagedSetError) as info:
        _publish(dest, NEW)
    msg = str(info.value)
    assert str(manifest) in msg and repr(entry) in msg and "points outside" in msg, msg
    assert victim.read_bytes() == b"not servelib's\n"
    assert _files(dest) == before and _stages_of(tmp_path) == []
    st = io.verify_set(dest)
    assert not st.complete and "points outside" in st.problems[0]
    # what the message says: remove the entry, run again
    m = json.loads(manifest.read_text())
    del m["files"][entry]
    manifest.write_bytes(io.manifest_bytes(m))
    _publish(dest, NEW)
    assert victim.read_bytes() == b"not servelib's\n" and io.verify_set(dest).complete


def test_a_manifest_that_lists_itself_is_refused(tmp_path):
    dest = _setup(tmp_path)
    _add_manifest_entry(dest, io.MANIFEST, dest / "claims.md")
    with pytest.raises(io.DamagedSetError, match=re.escape(f"{dest / io.MANIFEST}: entry 'MANIFEST.json' "
                                                           "lists the manifest itself")):
        _publish(dest, NEW)
    assert _files(dest) == {**OLD, **FOREIGN}


def test_a_journal_entry_outside_the_destination_is_refused(tmp_path, monkeypatch):
    """A committed publication whose journal lists ``../victim.txt`` among the files to remove:
    rolling it forward would delete a file outside the destination."""
    dest = _setup(tmp_path)
    victim = tmp_path / "victim.txt"
    victim.write_bytes(b"not servelib's\n")
    _leave_journal(monkeypatch, dest, NEW, step="committed")
    (stage,) = io.pending_stages(dest)
    journal = json.loads((stage / io.JOURNAL).read_text())
    journal["removed"].append("../victim.txt")
    (stage / io.JOURNAL).write_bytes(io.manifest_bytes(journal))
    with pytest.raises(io.DamagedSetError, match=re.escape(f"{stage / io.JOURNAL}") + ".*'../victim.txt'"):
        io.Publisher(dest, "--out").open()
    assert victim.read_bytes() == b"not servelib's\n" and (stage / io.JOURNAL).exists()


# ---------------------------------------------------------------------------------------------
# 4. a damaged journal: a clear message and a way out that works


@pytest.mark.parametrize("damage", ["truncated", "a list", "a wrong field", "another destination"])
def test_a_damaged_journal_stops_with_a_message_whose_remedy_works(tmp_path, monkeypatch, capsys, damage):
    dest = _setup(tmp_path)
    _leave_journal(monkeypatch, dest, NEW, step="rename:3")
    (stage,) = io.pending_stages(dest)
    path = stage / io.JOURNAL
    raw = path.read_bytes()
    journal = json.loads(raw)
    if damage == "truncated":
        path.write_bytes(raw[: len(raw) // 2])
    elif damage == "a list":
        path.write_text("[1, 2]\n")
    elif damage == "a wrong field":
        path.write_bytes(io.manifest_bytes({**journal, "replaced": "results.json"}))
    else:
        path.write_bytes(io.manifest_bytes({**journal, "dest": "elsewhere"}))
    for _ in range(2):  # every run says the same, and changes nothing
        with pytest.raises(io.DamagedSetError) as info:
            io.Publisher(dest, "--out").open()
        assert isinstance(info.value, OSError)  # the command line: one line, exit status 2
        msg = str(info.value)
        assert str(path) in msg and "journal" in msg, msg
    # the command: exit status 2 and one line naming the journal, before the pipeline runs
    assert cli.main(["reproduce", "--out", str(dest), "--recordings", str(tmp_path / "rec")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith(f"servelib: error: {path}: damaged journal"), err
    assert path.exists()
    # the remedy the message names: move the staging folder away, run again
    moved = re.search(r"move the staging folder (\S+) out of (\S+) ", msg)
    assert moved and Path(moved[1]) == stage and Path(moved[2]) == tmp_path, msg
    shutil.move(moved[1], tmp_path.parent / f"{tmp_path.name}-kept")
    _publish(dest, NEW2)
    st = io.verify_set(dest)
    assert st.complete and {n: (dest / n).read_bytes() for n in st.manifest["files"]} == NEW2
    assert _stages_of(tmp_path) == []


# ---------------------------------------------------------------------------------------------
# 5. integrity by content


def test_verify_set_finds_a_same_size_corruption(tmp_path):
    dest = _setup(tmp_path)
    p = dest / "figures" / "a.png"
    data = bytearray(p.read_bytes())
    data[len(data) // 2] ^= 0x01
    p.write_bytes(bytes(data))
    assert p.stat().st_size == len(OLD["figures/a.png"])
    st = io.verify_set(dest)
    assert not st.complete and st.problems == ["figures/a.png: content differs from the manifest"]


# ---------------------------------------------------------------------------------------------
# 6. the durability protocol, observed


def _record(monkeypatch) -> list:
    """Record every write, fsync, rename, link and unlink of :mod:`servelib.io` with its path."""
    events, fds = [], {}
    real = {op: getattr(io, op) for op in ("_open", "_write", "_fsync", "_replace", "_link", "_unlink")}

    def _open(path, flags, *a):
        fd = real["_open"](path, flags, *a)
        fds[fd] = os.path.abspath(path)
        return fd

    def _write(fd, data):
        events.append(("write", fds[fd]))
        return real["_write"](fd, data)

    def _fsync(fd):
        events.append(("fsync-dir" if os.path.isdir(fds[fd]) else "fsync", fds[fd]))
        return real["_fsync"](fd)

    def _replace(src, dst):
        events.append(("rename", os.path.abspath(src), os.path.abspath(dst)))
        return real["_replace"](src, dst)

    def _link(src, dst):
        events.append(("link", os.path.abspath(src), os.path.abspath(dst)))
        return real["_link"](src, dst)

    def _unlink(path):
        events.append(("unlink", os.path.abspath(path)))
        return real["_unlink"](path)

    for name, f in (("_open", _open), ("_write", _write), ("_fsync", _fsync), ("_replace", _replace),
                    ("_link", _link), ("_unlink", _unlink)):
        monkeypatch.setattr(io, name, f)
    return events


def _last(events, kind, path, before):
    return max((i for i, e in enumerate(events[:before]) if e[0] == kind and e[-1] == path), default=None)


def test_publish_fsyncs_each_file_before_its_rename_and_the_folders_after(tmp_path, monkeypatch):
    dest = _setup(tmp_path)
    events = _record(monkeypatch)
    _publish(dest, NEW)
    monkeypatch.undo()
    d = str(dest)
    into = [i for i, e in enumerate(events) if e[0] == "rename" and (os.path.dirname(e[2]) + "/").startswith(d + "/")]
    names = sorted(os.path.relpath(events[i][2], d) for i in into)
    assert names == sorted([*NEW, io.MANIFEST])
    journal = next(i for i, e in enumerate(events) if e[0] == "rename" and e[2].endswith(io.JOURNAL))
    stage = os.path.dirname(events[journal][2])
    # the journal: fsynced before its rename, and its folder after, all before the first rename into D
    assert _last(events, "fsync", events[journal][1], journal) > _last(events, "write", events[journal][1], journal)
    assert journal < _last(events, "fsync-dir", stage, into[0])
    # the backups (hard links) durable before the journal
    for i, e in enumerate(events):
        if e[0] == "link":
            assert i < _last(events, "fsync-dir", os.path.dirname(e[2]), journal), e
    manifest = into[-1]
    assert events[manifest][2] == os.path.join(d, io.MANIFEST), "the manifest is renamed last"
    for i in into:
        src, dst = events[i][1], events[i][2]
        fs = _last(events, "fsync", src, i)
        assert fs is not None and fs > (_last(events, "write", src, i) or -1), f"{dst} renamed before its fsync"
        # the folder the rename changed is fsynced after it: before the commit point for the files,
        # after it for the manifest
        later = [j for j, e in enumerate(events) if j > i and e == ("fsync-dir", os.path.dirname(dst))]
        assert later and (i == manifest or later[0] < manifest), f"{dst}: its folder is not fsynced after the rename"
    # the journal is removed only once the commit is durable
    gone = next(i for i, e in enumerate(events) if e == ("unlink", os.path.join(stage, io.JOURNAL)))
    assert _last(events, "fsync-dir", d, gone) > manifest
    # and the old set's files the new one drops are removed, durably, before the journal
    removed = [i for i, e in enumerate(events[:gone]) if e[0] == "unlink" and e[1].startswith(d + "/")]
    assert [os.path.relpath(events[i][1], d) for i in removed] == ["figures/only_old.png"]
    assert all(_last(events, "fsync-dir", os.path.dirname(events[i][1]), gone) > i for i in removed)


def test_rollback_fsyncs_the_restored_folders_before_dropping_the_journal(tmp_path, monkeypatch):
    """The restored files (``figures/``, ``tables/``) are durable in their folders before the
    journal, the last record of where the backups came from, is removed."""
    dest = _setup(tmp_path)
    _leave_journal(monkeypatch, dest, NEW, step="rename:4")
    events = _record(monkeypatch)
    assert "rolled back" in _recover(dest)
    monkeypatch.undo()
    (gone,) = [i for i, e in enumerate(events) if e[0] == "unlink" and e[1].endswith(io.JOURNAL)]
    restores = [e for e in events[:gone] if e[0] == "rename"]
    assert {os.path.relpath(e[2], dest) for e in restores} >= {"figures/a.png", "results.json"}
    for i, e in enumerate(events[:gone]):
        if e[0] in ("rename", "unlink"):
            folder = os.path.dirname(e[-1])
            assert any(x == ("fsync-dir", folder) for x in events[i + 1:gone]), f"{e}: {folder} not fsynced"
    assert _state(dest) == "old"


def test_a_signal_that_a_library_swallowed_still_stops_the_publication(tmp_path):
    # The handler raises Interrupted inside whatever runs when the signal lands; a library that
    # wraps an import in a bare except swallows it. The commit must still refuse to start.
    import signal

    dest = _setup(tmp_path)
    old_handlers = io.install_signal_handlers()
    try:
        try:
            io.on_signal(signal.SIGTERM, None)
        except BaseException:  # noqa: BLE001 - what the library does
            pass
        with pytest.raises(io.Interrupted) as exc:
            _publish(dest, NEW)
        assert exc.value.signum == signal.SIGTERM
    finally:
        for sig, handler in old_handlers.items():
            signal.signal(sig, handler)
        io.forget_signals()
    assert _state(dest) == "old"
    assert not [p for p in dest.parent.iterdir() if p.name not in ("paper",)], "staging debris left"
    assert _publish(dest, NEW) and _state(dest) == "new"  # the next run publishes


def test_a_swallowed_signal_makes_the_command_exit_143_with_nothing_published(tmp_path, monkeypatch, capsys):
    import signal

    dest = _setup(tmp_path)

    def run(args):  # a run whose signal some import swallowed, then publishes
        try:
            io.on_signal(signal.SIGTERM, None)
        except BaseException:  # noqa: BLE001
            pass
        _publish(dest, NEW)
        return 0

    monkeypatch.setattr(cli, "_run", run)
    status = cli.main(["reproduce", "--out", str(dest)])
    assert status == 143
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "SIGTERM" in err[0] and "nothing was published" in err[0]
    assert _state(dest) == "old"
    assert io.signal_seen() is None  # forgotten for the next run in this process
