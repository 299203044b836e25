"""Durable file writes and publishing a set of files as one transaction.

Single files
------------
:func:`atomic_path` / :func:`atomic_write_text` / :func:`atomic_write_bytes` write to a temporary
file beside the target, ``fsync`` it, rename it over the target and ``fsync`` the folder: a
failure never leaves a partial file, and the old file is never truncated before its replacement
is on disk.

Sets of files (``servelib reproduce``'s ``--out`` and ``--recordings``)
------------------------------------------------------------------------
A *destination* folder ``D`` may hold files that are not outputs (``paper/README.md``, the nested
set ``paper/physics/``). The files a run owns are exactly those listed in ``D/MANIFEST.json``
(relative path, size, SHA-256, plus the run's ``set`` description); nothing else in ``D`` is ever
touched. :func:`verify_set` checks ``D`` against its manifest.

:class:`Publisher` publishes a staged set into ``D``:

``D`` is taken at its real path (symlinks resolved) throughout: a second way to the same folder
meets the same lock and the same staging folders.

1. **Lock.** ``fcntl.flock`` on ``<parent>/.servelib-<D.name>.lock`` (non-blocking); the holder's
   pid and start time are in the file, so a second run into the same ``D`` stops with a message
   naming the first. The lock is held from before the pipeline runs until the set is published.
2. **Recover.** Staging folders of killed runs into ``D`` are debris: one with a journal is rolled
   back or forward (below), then every one is removed; one line says so. A staging folder is
   ``D``'s when its name, parsed exactly as ``.servelib-stage-<identity>-<pid>-<rand>``, has
   ``D.name`` as identity (``.`` for one inside ``D``): never a sibling's (``D-2``), whatever
   characters the names hold. A manifest of ``D`` with an entry outside ``D`` is refused here.
3. **Stage.** Every new file is written into ``<parent>/.servelib-stage-<D.name>-<pid>-<rand>/new/``
   (the parent is on ``D``'s filesystem; when ``D`` is itself a mount point the staging folder
   is ``D/.servelib-stage-.-<pid>-<rand>``), each file and folder fsynced, and its
   ``MANIFEST.json`` last.
4. **Back up.** Every file of ``D`` the swap will replace or remove is hard-linked into the
   staging folder's ``old/`` (no copy; a file that cannot be linked, e.g. an immutable one,
   fails here, before ``D`` is touched), then ``JOURNAL.json`` (what is replaced, added,
   removed) is written durably.
5. **Swap.** The new files are renamed over the old ones, then ``MANIFEST.json``: **the rename of
   the manifest is the commit point**. Then the old set's files that the new set does not hold
   are removed and the staging folder is deleted.

Recovery (in-process on an error or a signal, or by the next run after a SIGKILL or power loss)
reads the journal: if ``D/MANIFEST.json`` is the new manifest the swap committed and is rolled
forward (remaining removals); otherwise it is rolled back (backups renamed back, added files
removed, the old manifest restored). Both directions are idempotent, so a recovery interrupted in
turn is finished by the next one. Between the first rename and recovery, :func:`verify_set`
reports the folder as an interrupted publication.

No entry of a manifest or a journal is followed before :func:`check_entries` has found it inside
``D`` (relative, no ``..``, no symlinked folder leading out); a damaged journal (truncated, of
another shape, naming another destination) is not guessed at. Both raise
:class:`DamagedSetError` naming the file, the entry and what to do, before anything is changed.

Durability: every file is fsynced before the rename that publishes it, and every folder a rename
or an unlink changed is fsynced after it: the staged files' folders and the journal's before the
first rename into ``D``, ``D``'s folders before the manifest's rename (the commit point), ``D``
after it, and the restored folders of a rollback before its journal is removed.

The functions below that touch the disk (``_open``, ``_write``, ``_fsync``, ``_replace``,
``_link``, ``_unlink``, ``_rmtree``) are module attributes so that the fault tests can make any
one of them fail; :data:`HOOK` is called at every step with the step's name.
"""

from __future__ import annotations

import contextlib
import errno
import fcntl
import hashlib
import json
import os
import re
import secrets
import shutil
import signal
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

MANIFEST = "MANIFEST.json"
JOURNAL = "JOURNAL.json"
MANIFEST_FORMAT = "servelib-set/1"
STAGE_PREFIX = ".servelib-stage-"
_CHUNK = 1 << 20

# Disk operations, module attributes so that tests can inject faults (see the module docstring).
_open = os.open
_write = os.write
_fsync = os.fsync
_replace = os.replace
_link = os.link
_unlink = os.unlink
_rmtree = shutil.rmtree


def HOOK(step: str) -> None:  # noqa: N802 - replaced by the fault tests
    """Called before each publishing step (a no-op; the fault tests pause or fail here)."""


class PublishError(OSError):
    """Publishing failed; ``D`` holds its previous complete set (the message says how)."""


class LockedError(OSError):
    """Another run holds the destination's lock."""


class DamagedSetError(PublishError):
    """A manifest or journal that cannot be followed safely: damaged, of the wrong shape, or with an
    entry that points outside its destination. Nothing was changed; the message names the file,
    the entry and what to do."""

    def __init__(self, path: str | os.PathLike, problem: str):
        super().__init__(errno.EINVAL, problem, str(path))

    def __str__(self) -> str:
        return f"{self.filename}: {self.strerror}"


# ---------------------------------------------------------------------------------------------
# single files


def fsync_dir(path: str | os.PathLike) -> None:
    """``fsync`` a folder, so that renames and new entries in it are durable."""
    fd = _open(str(path), os.O_RDONLY | getattr(os, "O_DIRECTORY", 0))
    try:
        _fsync(fd)
    finally:
        os.close(fd)


def fsync_file(path: str | os.PathLike) -> None:
    """``fsync`` an existing file's data."""
    fd = _open(str(path), os.O_RDONLY)
    try:
        _fsync(fd)
    finally:
        os.close(fd)


def write_bytes_durably(path: str | os.PathLike, data: bytes, mode: int = 0o644) -> None:
    """Create ``path`` (must not exist), write ``data`` completely and ``fsync`` it. An error
    (``ENOSPC``, ``EIO``) removes the partial file and propagates."""
    fd = _open(str(path), os.O_WRONLY | os.O_CREAT | os.O_EXCL, mode)
    try:
        view = memoryview(data)
        while view:
            n = _write(fd, view[:_CHUNK])
            view = view[n:]
        _fsync(fd)
    except BaseException:
        os.close(fd)
        with contextlib.suppress(OSError):
            os.unlink(path)
        raise
    os.close(fd)


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike):
    """Yield a temporary path beside ``path``; on a clean exit it is fsynced, renamed to ``path``
    (mode 0644) and the folder fsynced; on an exception it is deleted. The folder is created if
    missing."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    os.close(fd)
    try:
        yield Path(tmp)
        os.chmod(tmp, 0o644)
        fsync_file(tmp)
        _replace(tmp, path)
        fsync_dir(path.parent)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise


def atomic_write_bytes(path: str | os.PathLike, data: bytes) -> Path:
    """Write ``data`` to ``path`` atomically and durably; returns ``path``."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.parent / f".{path.name}.{secrets.token_hex(4)}.tmp"
    write_bytes_durably(tmp, data)
    try:
        _replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise
    fsync_dir(path.parent)
    return path


def atomic_write_text(path: str | os.PathLike, text: str) -> Path:
    """Write ``text`` (UTF-8, newlines as given) to ``path`` atomically; returns ``path``."""
    return atomic_write_bytes(path, text.encode("utf-8"))


def sha256_file(path: str | os.PathLike) -> str:
    """SHA-256 (hex) of a file's bytes."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(_CHUNK), b""):
            h.update(block)
    return h.hexdigest()


# ---------------------------------------------------------------------------------------------
# manifests


def set_files(root: Path) -> list[str]:
    """Every file below ``root`` (relative POSIX paths, sorted), the manifest excluded."""
    return sorted(p.relative_to(root).as_posix() for p in root.rglob("*")
                  if p.is_file() and p.name != MANIFEST)


def build_manifest(root: str | os.PathLike, description: dict | None = None) -> dict:
    """The manifest of the files below ``root``: ``{"format", "set", "files": {path: {size, sha256}}}``."""
    root = Path(root)
    files = {n: {"size": (root / n).stat().st_size, "sha256": sha256_file(root / n)} for n in set_files(root)}
    return {"format": MANIFEST_FORMAT, "set": dict(description or {}), "files": files}


def manifest_bytes(manifest: dict) -> bytes:
    return (json.dumps(manifest, indent=1, sort_keys=True) + "\n").encode("utf-8")


def check_entries(names, listed_in: str | os.PathLike, root: str | os.PathLike, remedy: str | None = None) -> None:
    """Check that every name of ``names`` is a relative POSIX path that stays inside ``root`` (no
    ``..``, no ``.``, no empty part, not absolute, no backslash or NUL, no folder on the way that
    is a symlink leading out of ``root``); else :class:`DamagedSetError` naming ``listed_in`` (the
    manifest or journal) and the entry, and ``remedy`` (by default: remove the entry or the file
    and run again). Entries of manifests and journals are checked before any of them is followed."""
    root = os.path.realpath(root)
    inside = {}  # folder (relative) -> whether its real path is inside root
    for name in names:
        if not isinstance(name, str) or not name:
            raise DamagedSetError(listed_in, f"entry {name!r} is not a file name")
        parts = name.split("/")
        bad = (name.startswith("/") or "\\" in name or "\0" in name
               or any(part in ("", ".", "..") for part in parts))
        if not bad:
            folder = "/".join(parts[:-1])
            if folder not in inside:
                real = os.path.realpath(os.path.join(root, folder)) if folder else root
                inside[folder] = real == root or real.startswith(root.rstrip(os.sep) + os.sep)
            bad = not inside[folder]
        if bad:
            remedy = remedy or "remove that entry (or the whole file) and run again"
            raise DamagedSetError(listed_in, f"entry {name!r} points outside {root}; servelib does not follow "
                                  f"it: {remedy}")


def read_manifest(dest: str | os.PathLike) -> dict | None:
    """``D/MANIFEST.json`` parsed, or None when absent; a malformed one raises ``ValueError``, one
    with an entry outside ``D`` :class:`DamagedSetError` (:func:`check_entries`)."""
    p = Path(dest) / MANIFEST
    try:
        raw = p.read_bytes()
    except FileNotFoundError:
        return None
    m = json.loads(raw.decode("utf-8"))
    if not isinstance(m, dict) or m.get("format") != MANIFEST_FORMAT or not isinstance(m.get("files"), dict):
        raise ValueError(f"{p}: not a servelib manifest")
    check_entries(m["files"], p, dest)
    for name, meta in m["files"].items():
        if name == MANIFEST:
            raise DamagedSetError(p, f"entry {name!r} lists the manifest itself; remove that entry and run again")
        if (not isinstance(meta, dict) or not isinstance(meta.get("sha256"), str)
                or not isinstance(meta.get("size"), int) or isinstance(meta.get("size"), bool)):
            raise ValueError(f"{p}: entry {name!r} lacks its size or SHA-256")
    return m


@dataclass
class SetStatus:
    """What :func:`verify_set` found: ``complete`` when every listed file is present with its size
    and SHA-256 and no publication is pending."""

    complete: bool
    manifest: dict | None
    problems: list = field(default_factory=list)
    manifest_sha256: str | None = None

    def __bool__(self) -> bool:
        return self.complete


_STAGE_NAME = re.compile(re.escape(STAGE_PREFIX) + r"(?P<dest>.+)-(?P<pid>[0-9]+)-(?P<rand>[0-9a-f]{8})")


def real_dest(dest: str | os.PathLike) -> Path:
    """The destination's real path (symlinks resolved; ``.`` and ``x/..`` get a name and a
    parent): what the lock, the staging folders and the journal name."""
    return Path(os.path.realpath(dest))


def stage_identity(dest: Path, stage_parent: Path) -> str:
    """What a staging folder of ``dest`` (a real path) in ``stage_parent`` records in its name and
    its journal: ``dest``'s name when it sits beside ``dest``, ``"."`` when inside it (a
    destination that is a mount point)."""
    return "." if stage_parent == dest else (dest.name or "root")


def pending_stages(dest: str | os.PathLike) -> list[Path]:
    """Staging folders of publications into ``dest`` (a live run's or a killed run's): the folders
    beside ``dest`` (or inside it) whose name, parsed exactly, records ``dest``
    (:func:`stage_identity`); never a sibling's, whatever the names hold."""
    dest = real_dest(dest)
    found = []
    for parent in {dest.parent, dest}:
        want = stage_identity(dest, parent)
        with contextlib.suppress(OSError):
            for entry in os.scandir(parent):
                m = _STAGE_NAME.fullmatch(entry.name)
                if m and m["dest"] == want and entry.is_dir(follow_symlinks=False):
                    found.append(Path(entry.path))
    return sorted(found)


def verify_set(dest: str | os.PathLike) -> SetStatus:
    """Check ``dest`` against ``dest/MANIFEST.json``: every listed file present, with its size and
    SHA-256, and no interrupted publication (a staging folder with a journal) pending.

    Returns a :class:`SetStatus` (truthy when complete); never raises for a damaged folder.
    """
    dest = Path(dest)
    try:
        m = read_manifest(dest)
    except (ValueError, OSError) as exc:
        return SetStatus(False, None, [f"unreadable manifest: {exc}"])
    problems = []
    if m is None:
        return SetStatus(False, None, [f"no {MANIFEST} in {dest}"])
    for name, meta in sorted(m["files"].items()):
        p = dest / name
        try:
            if p.stat().st_size != meta["size"] or sha256_file(p) != meta["sha256"]:
                problems.append(f"{name}: content differs from the manifest")
        except OSError as exc:
            problems.append(f"{name}: {exc.strerror or exc}")
    if any((s / JOURNAL).exists() for s in pending_stages(dest)):
        problems.append("an interrupted publication is pending (the next servelib reproduce recovers it)")
    return SetStatus(not problems, m, problems, hashlib.sha256(manifest_bytes(m)).hexdigest())


# ---------------------------------------------------------------------------------------------
# the lock


class DestinationLock:
    """An exclusive ``fcntl.flock`` on ``<parent>/.servelib-<name>.lock`` for one destination.

    Non-blocking: a second holder gets :class:`LockedError` naming the first (pid, start time).
    The lock file is removed on release (checked by inode, so a waiting run never locks a removed
    file)."""

    def __init__(self, dest: str | os.PathLike, option: str = "destination"):
        self.given = Path(dest)
        self.dest = real_dest(dest)  # a second way to the same folder (a symlink) meets the same lock
        self.option = option
        self.path = self.dest.parent / f".servelib-{self.dest.name or 'root'}.lock"
        self.fd = None

    def acquire(self) -> "DestinationLock":
        self.path.parent.mkdir(parents=True, exist_ok=True)
        while True:
            fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                holder = ""
                with contextlib.suppress(OSError, ValueError):
                    info = json.loads(os.pread(fd, 4096, 0).decode() or "{}")
                    holder = f" (pid {info.get('pid')}, started {info.get('started')})"
                os.close(fd)
                via = "" if os.path.abspath(self.given) == str(self.dest) else f" (reached as {self.given})"
                raise LockedError(errno.EBUSY, f"{self.option} {self.dest}{via} is being written by another "
                                  f"servelib reproduce{holder}; wait for it to finish", str(self.dest)) from None
            try:  # the file we locked must still be the one at the path
                same = os.fstat(fd).st_ino == os.stat(self.path).st_ino
            except FileNotFoundError:
                same = False
            if same:
                break
            os.close(fd)
        info = {"pid": os.getpid(), "started": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())}
        os.ftruncate(fd, 0)
        os.pwrite(fd, json.dumps(info).encode(), 0)
        self.fd = fd
        return self

    def release(self) -> None:
        if self.fd is None:
            return
        with contextlib.suppress(OSError):
            os.unlink(self.path)
        os.close(self.fd)  # closing drops the flock
        self.fd = None

    def __enter__(self):
        return self.acquire()

    def __exit__(self, *exc):
        self.release()
        return False


# ---------------------------------------------------------------------------------------------
# publishing


def _stage_parent(dest: Path) -> Path:
    """Where the staging folder of ``dest`` goes: its parent, or ``dest`` itself when ``dest`` is
    a mount point (another filesystem than its parent; a rename across them would fail)."""
    parent = dest.parent
    with contextlib.suppress(OSError):
        if dest.is_dir() and os.stat(dest).st_dev != os.stat(parent).st_dev:
            return dest
    return parent


_SIGNALS = {"depth": 0, "signum": None, "seen": None}


def on_signal(signum, frame) -> None:
    """SIGINT/SIGTERM handler (:func:`install_signal_handlers`): raises :class:`Interrupted`, or,
    inside :func:`deferred_signals` (a swap in progress), records the signal for the swap to act
    on at its next step (:func:`_raise_if_signalled`).

    The first signal is also remembered for the rest of the run (:func:`signal_seen`): a library
    that catches the :class:`Interrupted` it raised (a bare ``except`` around an import of an
    extension module) cannot make the run publish, because :meth:`Publisher.commit` refuses to
    start once a signal was seen."""
    if _SIGNALS["seen"] is None:
        _SIGNALS["seen"] = signum
    if _SIGNALS["depth"]:
        _SIGNALS["signum"] = signum
        return
    raise Interrupted(signum)


def install_signal_handlers() -> dict:
    """Handle SIGINT and SIGTERM with :func:`on_signal` (main thread); returns the old handlers."""
    forget_signals()
    old = {}
    for sig in (signal.SIGINT, signal.SIGTERM):
        with contextlib.suppress(ValueError):  # not the main thread
            old[sig] = signal.signal(sig, on_signal)
    return old


@contextlib.contextmanager
def deferred_signals():
    """A section that a signal does not cut short: :func:`on_signal` only records it."""
    _SIGNALS["depth"] += 1
    try:
        yield
    finally:
        _SIGNALS["depth"] -= 1


def forget_signals() -> None:
    """Forget the signals of a finished run (:func:`signal_seen`, the deferred one)."""
    _SIGNALS["seen"] = _SIGNALS["signum"] = None


def signal_seen() -> int | None:
    """The first SIGINT/SIGTERM :func:`on_signal` handled since :func:`install_signal_handlers`,
    or None."""
    return _SIGNALS["seen"]


def take_deferred_signal() -> int | None:
    """The signal recorded during :func:`deferred_signals` (cleared), or None."""
    s, _SIGNALS["signum"] = _SIGNALS["signum"], None
    return s


def _raise_if_signalled() -> None:
    """Raise :class:`Interrupted` when a signal was recorded (the swap has not committed yet)."""
    if _SIGNALS["signum"] is not None:
        raise Interrupted(take_deferred_signal())


class Interrupted(BaseException):
    """A signal (SIGINT, SIGTERM) stopped the run before the commit point; nothing was published."""

    def __init__(self, signum: int):
        super().__init__(signum)
        self.signum = signum


class Publisher:
    """Publish one new set of files into a destination folder ``dest`` as one transaction
    (module docstring). Use as a context manager after :meth:`open`::

        pub = Publisher(dest, option="--out").open(progress)   # lock, recover, make the stage
        ... write files below pub.new ...
        pub.commit(description)                                 # manifest, backup, swap

    An exception before :meth:`commit` finishes leaves ``dest`` as it was; :meth:`close` removes the
    staging folder and releases the lock.
    """

    def __init__(self, dest: str | os.PathLike, option: str = "destination", legacy: tuple = ()):
        self.dest = real_dest(dest)  # "." and "x/.." have a name and a parent; symlinks resolved
        self.option = option
        self.legacy = tuple(legacy)  # glob patterns owned by a set written before manifests existed
        self.lock = DestinationLock(dest, option)  # names the path as given in its message
        self.stage: Path | None = None
        self.committed = False

    @property
    def new(self) -> Path:
        return self.stage / "new"

    def open(self, progress=None) -> "Publisher":
        self.lock.acquire()
        try:
            msg = recover(self.dest)
            if msg and progress:
                progress(f"[servelib] {self.option} {self.dest}: {msg}")
            self._old_manifest()  # a manifest naming files outside dest is refused before any work
            parent = _stage_parent(self.dest)
            parent.mkdir(parents=True, exist_ok=True)
            self.identity = stage_identity(self.dest, parent)
            self.stage = parent / f"{STAGE_PREFIX}{self.identity}-{os.getpid()}-{secrets.token_hex(4)}"
            self.stage.mkdir()
            self.new.mkdir()
        except BaseException:
            self.close()
            raise
        return self

    def close(self) -> None:
        try:
            if self.stage is not None and self.stage.exists() and not (self.stage / JOURNAL).exists():
                with contextlib.suppress(OSError):  # debris the next run removes
                    _rmtree(self.stage)
        finally:
            self.lock.release()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
        return False

    # -- the transaction ------------------------------------------------------------------------

    def commit(self, description: dict | None = None, *, interruptible: bool = True) -> dict:
        """Make the staged files durable, write their manifest and swap them into ``dest``.
        Returns the new manifest.

        A signal handled by :func:`on_signal` during the swap stops it before the commit point
        (rolled back, :class:`Interrupted` raised) or, once the manifest is renamed, is left
        recorded (:func:`take_deferred_signal`) and the swap completes. With
        ``interruptible=False`` (a run that already committed another destination) it completes
        in any case. A signal seen earlier in the run (:func:`signal_seen`), even one whose
        :class:`Interrupted` something caught, stops an interruptible commit before it starts."""
        if interruptible and signal_seen() is not None:
            raise Interrupted(signal_seen())
        new = self.new
        HOOK("fsync-staged")
        for name in set_files(new):
            fsync_file(new / name)
        for d in sorted({(new / n).parent for n in set_files(new)} | {new}):
            fsync_dir(d)
        manifest = build_manifest(new, description)
        HOOK("write-manifest")
        write_bytes_durably(new / MANIFEST, manifest_bytes(manifest))
        fsync_dir(new)
        old = self._old_manifest()
        names = sorted(manifest["files"])
        if old is not None:
            old_names = sorted(old.get("files", {}))
        else:  # a folder from before manifests: the files its layout owns
            old_names = sorted({p.relative_to(self.dest).as_posix() for pat in self.legacy
                                for p in self.dest.glob(pat) if p.is_file()})
        replaced = [n for n in names + [MANIFEST] if (self.dest / n).is_file()]
        removed = [n for n in old_names if n not in manifest["files"] and (self.dest / n).is_file()]
        added = [n for n in names + [MANIFEST] if n not in replaced]
        HOOK("backup")
        backup = self.stage / "old"
        for n in replaced + removed:
            (backup / n).parent.mkdir(parents=True, exist_ok=True)
            _link(self.dest / n, backup / n)
        for d in sorted({(backup / n).parent for n in replaced + removed} | {backup}) if backup.exists() else ():
            fsync_dir(d)
        journal = {"dest": self.identity, "new_manifest_sha256": hashlib.sha256(manifest_bytes(manifest)).hexdigest(),
                   "replaced": replaced, "added": added, "removed": removed, "pid": os.getpid()}
        HOOK("write-journal")
        write_bytes_durably(self.stage / (JOURNAL + ".tmp"), manifest_bytes(journal))
        _replace(self.stage / (JOURNAL + ".tmp"), self.stage / JOURNAL)
        fsync_dir(self.stage)
        with deferred_signals():
            try:
                self._swap(names, removed, interruptible)
            except BaseException:
                if (self.stage / JOURNAL).exists():  # else finished: committed, only cleanup failed
                    rollback_or_forward(self.dest, self.stage)  # leaves the journal if it fails in turn
                raise
        self.committed = True
        return manifest

    def _old_manifest(self) -> dict | None:
        try:
            return read_manifest(self.dest)
        except ValueError:
            return None

    def _swap(self, names: list[str], removed: list[str], interruptible: bool = True) -> None:
        new, dest = self.new, self.dest
        dirs = set()
        for i, n in enumerate(names):
            HOOK(f"rename:{i}")
            if interruptible:
                _raise_if_signalled()
            (dest / n).parent.mkdir(parents=True, exist_ok=True)
            _replace(new / n, dest / n)
            dirs.add((dest / n).parent)
        for d in sorted(dirs):
            fsync_dir(d)
        HOOK("commit")
        if interruptible:
            _raise_if_signalled()
        _replace(new / MANIFEST, dest / MANIFEST)  # the commit point
        fsync_dir(dest)
        HOOK("committed")
        finish(dest, self.stage)


def read_journal(dest: Path, stage: Path) -> dict:
    """``stage/JOURNAL.json`` parsed and checked: an object naming ``dest`` (:func:`stage_identity`),
    the new manifest's SHA-256 and the lists ``replaced``, ``added``, ``removed`` of entries inside
    ``dest`` (:func:`check_entries`). A damaged one (truncated, not JSON, another shape) raises
    :class:`DamagedSetError` naming the file and what to do; nothing is followed before."""
    path = stage / JOURNAL
    remedy = (f"move the staging folder {stage} out of {stage.parent} (its old/ holds the files the "
              "interrupted run replaced) and run again")
    try:
        journal = json.loads(path.read_bytes().decode("utf-8"))
    except (UnicodeDecodeError, ValueError) as exc:
        raise DamagedSetError(path, f"damaged journal (not valid JSON: {exc}), the interrupted publication "
                              f"cannot be finished from it: {remedy}") from None
    lists = ("replaced", "added", "removed")
    sha = journal.get("new_manifest_sha256") if isinstance(journal, dict) else None
    if (not isinstance(journal, dict) or not isinstance(sha, str) or not re.fullmatch(r"[0-9a-f]{64}", sha)
            or not all(isinstance(journal.get(k), list) for k in lists)):
        raise DamagedSetError(path, f"damaged journal (not an object with new_manifest_sha256, {', '.join(lists)}), "
                              f"the interrupted publication cannot be finished from it: {remedy}")
    if journal.get("dest") != stage_identity(dest, stage.parent):
        raise DamagedSetError(path, f"damaged journal (it names the destination {journal.get('dest')!r}, not "
                              f"{stage_identity(dest, stage.parent)!r}): {remedy}")
    check_entries([n for k in lists for n in journal[k]], path, dest, remedy)
    return journal


def _fsync_dirs(dest: Path, names) -> None:
    """``fsync`` the existing folders of ``dest`` that hold (or held) ``names``, and ``dest``."""
    for d in sorted({(dest / n).parent for n in names} | {dest}, key=lambda p: -len(p.parts)):
        if d.is_dir():
            fsync_dir(d)


def finish(dest: Path, stage: Path) -> None:
    """Roll a committed publication forward: remove the old set's files the new set does not
    hold (unless changed since), then the staging folder."""
    journal = read_journal(dest, stage)
    for i, n in enumerate(journal["removed"]):
        HOOK(f"remove:{i}")
        p, b = dest / n, stage / "old" / n
        with contextlib.suppress(FileNotFoundError):
            if not b.exists() or os.path.samefile(p, b):
                _unlink(p)
    _prune_empty_dirs(dest, [n for n in journal["removed"]])
    _fsync_dirs(dest, journal["removed"])
    HOOK("cleanup")
    _unlink(stage / JOURNAL)  # from here on the staging folder is debris the next run removes
    with contextlib.suppress(OSError):
        _rmtree(stage)


def rollback(dest: Path, stage: Path) -> None:
    """Undo an uncommitted publication: backups renamed back, added files removed, their folders
    fsynced, then the journal removed."""
    journal = read_journal(dest, stage)
    new_sha = journal["new_manifest_sha256"]
    for i, n in enumerate(journal["replaced"] + journal["removed"]):
        HOOK(f"restore:{i}")
        b, p = stage / "old" / n, dest / n
        if b.exists() and not (p.exists() and os.path.samefile(b, p)):  # else never replaced
            p.parent.mkdir(parents=True, exist_ok=True)
            _replace(b, p)
    for n in journal["added"]:
        p = dest / n
        if p.is_file() and not (stage / "new" / n).exists():  # it was moved in from the stage
            if n == MANIFEST and hashlib.sha256(p.read_bytes()).hexdigest() != new_sha:
                continue
            _unlink(p)
    _prune_empty_dirs(dest, journal["added"])
    _fsync_dirs(dest, journal["replaced"] + journal["removed"] + journal["added"])
    _unlink(stage / JOURNAL)
    _rmtree(stage)


def rollback_or_forward(dest: Path, stage: Path) -> str:
    """Finish the publication journaled in ``stage``: forward when ``dest``'s manifest is the new
    one (committed), back otherwise. Returns ``"rolled forward"`` or ``"rolled back"``."""
    journal = read_journal(dest, stage)
    cur = dest / MANIFEST
    committed = cur.is_file() and hashlib.sha256(cur.read_bytes()).hexdigest() == journal["new_manifest_sha256"]
    if committed:
        finish(dest, stage)
        return "rolled forward"
    rollback(dest, stage)
    return "rolled back"


def _prune_empty_dirs(dest: Path, names) -> None:
    for d in sorted({(dest / n).parent for n in names}, key=lambda p: -len(p.parts)):
        while d != dest and d.is_relative_to(dest):
            try:
                d.rmdir()
            except OSError:
                break
            d = d.parent


def recover(dest: str | os.PathLike) -> str:
    """Clean up after killed runs into ``dest`` (call with the lock held): finish journaled
    publications (forward or back) and remove staging folders. Returns a one-line summary, or
    ``""`` when there was nothing to do."""
    dest = real_dest(dest)
    done = []
    for st in pending_stages(dest):
        pid = _STAGE_NAME.fullmatch(st.name)["pid"]
        if (st / JOURNAL).exists():
            done.append(f"{rollback_or_forward(dest, st)} an interrupted publication (pid {pid})")
        else:
            done.append(f"removed the staging folder of an interrupted run (pid {pid})")
            _rmtree(st)
    return "; ".join(done)
