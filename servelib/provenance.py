"""What made an artifact: a digest of the code and data that feed it, package versions, command.

Every artifact of ``servelib reproduce`` carries :func:`provenance`. It names what the bytes were
computed from, not where a checkout happens to stand:

* ``inputs_sha256`` - SHA-256 over ``code_sha256`` and ``data.sha256`` (below): equal digests, equal
  inputs. It changes exactly when a source file or a data file changes, so a clean, up-to-date
  checkout regenerates its committed artifacts byte for byte (``git status`` stays clean), while
  a change that alters an artifact shows up as a changed artifact that must be committed with it.
* ``code_sha256`` - SHA-256 over every ``servelib/**/*.py`` (paths relative to the package,
  sorted, each as ``path NUL size NUL bytes``).
* ``data`` - the data folder: ``source`` (``"repository"`` for the committed ``data/``, or
  ``"SERVELIB_DATA"``), ``committed`` (false for a ``SERVELIB_DATA`` folder), ``sha256`` over its
  ``**/*.toml`` files (same recipe; the chains of ``chains/`` included) and ``files`` (their
  names). No absolute path is recorded.
* ``packages`` - versions of :data:`PACKAGES`; ``python`` - the interpreter version.
* ``command`` - the command line (program without its folder), or the canonical
  ``servelib reproduce --mode M --serve S`` that :mod:`servelib.artifacts` passes (output folders
  do not change any byte of the content, so they are left out).

No timestamps, host names or absolute paths, so two runs with equal inputs give equal dicts.
"""

from __future__ import annotations

import contextlib
import copy
import hashlib
import os
import shlex
import sys
from importlib import metadata
from pathlib import Path

from servelib.errors import InputError

#: Packages whose versions go into :func:`provenance` (distribution names).
PACKAGES = ("numpy", "scipy", "cvxpy", "osqp", "rerun-sdk", "matplotlib", "servelib")
#: The keys :func:`provenance` returns (what :func:`_check_provenance` requires).
KEYS = ("inputs_sha256", "code_sha256", "data", "packages", "python", "command")

_PACKAGE_DIR = Path(__file__).resolve().parent
_FIXED: list[dict] = []  # the provenance of the run in progress (:func:`fixed`)


def tree_digest(root: str | os.PathLike, pattern: str) -> tuple[str, list[str]]:
    """SHA-256 (hex) over the files below ``root`` matching ``pattern`` (a ``Path.glob`` pattern),
    and their relative POSIX paths, sorted. Each file contributes ``path NUL size NUL bytes``, so
    a rename, a move or an edit changes the digest; ``__pycache__`` folders are skipped."""
    root = Path(root)
    h = hashlib.sha256()
    names = sorted(p.relative_to(root).as_posix() for p in root.glob(pattern)
                   if p.is_file() and "__pycache__" not in p.parts)
    for name in names:
        raw = (root / name).read_bytes()
        h.update(name.encode("utf-8") + b"\0" + str(len(raw)).encode() + b"\0" + raw)
    return h.hexdigest(), names


def code_digest() -> str:
    """:func:`tree_digest` of servelib's own ``**/*.py``."""
    return tree_digest(_PACKAGE_DIR, "**/*.py")[0]


def data_identity() -> dict:
    """The data folder's identity: ``{"source", "committed", "sha256", "files"}`` (see module)."""
    from servelib.params import data_dir

    folder = data_dir()
    external = bool(os.environ.get("SERVELIB_DATA"))
    digest, names = tree_digest(folder, "**/*.toml")
    return {"source": "SERVELIB_DATA" if external else "repository", "committed": not external,
            "sha256": digest, "files": names}


def package_versions(packages=PACKAGES) -> dict:
    """``{distribution: version}`` for ``packages`` (``"not installed"`` where absent)."""
    out = {}
    for p in packages:
        try:
            out[p] = metadata.version(p)
        except metadata.PackageNotFoundError:
            out[p] = "not installed"
    return out


def provenance(command: str | None = None) -> dict:
    """Where an artifact comes from (keys :data:`KEYS`, described in the module docstring).

    Parameters
    ----------
    command : str, optional
        The command line to record; default ``sys.argv`` (program name without its folder).

    Returns
    -------
    dict
        JSON-ready; equal for equal code, data, packages, Python and command. Inside
        :func:`fixed` (a run of ``servelib reproduce``) and without ``command``, a copy of the
        run's provenance, so that every artifact of one run carries one stamp.
    """
    if command is None and _FIXED:
        return copy.deepcopy(_FIXED[-1])
    if command is None:
        argv = list(sys.argv) or ["python"]
        argv[0] = Path(argv[0]).name or "python"
        command = shlex.join(argv)
    code, data = code_digest(), data_identity()
    inputs = hashlib.sha256(f"code {code}\ndata {data['sha256']}\n".encode()).hexdigest()
    return {"inputs_sha256": inputs, "code_sha256": code, "data": data, "packages": package_versions(),
            "python": ".".join(map(str, sys.version_info[:3])), "command": str(command)}


@contextlib.contextmanager
def fixed(prov: dict):
    """Within the block, :func:`provenance` without arguments returns ``prov`` (one stamp per run,
    whatever writer asks for it and however the program was started)."""
    _FIXED.append(_check_provenance(copy.deepcopy(prov)))
    try:
        yield prov
    finally:
        _FIXED.pop()


def _check_provenance(prov) -> dict:
    if not isinstance(prov, dict) or not {"inputs_sha256", "command"} <= set(prov):
        raise InputError("provenance must be a dict with keys inputs_sha256, command "
                         f"(see servelib.provenance.provenance), got {prov!r}")
    return prov


def stamp(prov: dict) -> str:
    """The one-line stamp printed in text artifacts: ``inputs_sha256=<hex>`` plus ``data=SERVELIB_DATA``
    when the data are not the committed ones."""
    s = f"inputs_sha256={prov.get('inputs_sha256', 'unknown')}"
    data = prov.get("data") or {}
    if data and not data.get("committed", True):
        s += f"; data={data.get('source')} (not the committed data, sha256 {data.get('sha256', '')[:16]})"
    return s


#: The file of a set that records the environment of the run that made it (:func:`environment`).
ENVIRONMENT = "ENVIRONMENT.json"
#: Keys of :func:`provenance` that describe the machine rather than the inputs.
ENVIRONMENT_KEYS = ("packages", "python")


def portable(prov: dict) -> dict:
    """The stamp of a committed content file: :func:`provenance` without the machine's package
    versions and interpreter (those go to the set's :data:`ENVIRONMENT` record), so that another
    machine with other versions writes the same bytes for the same inputs and results."""
    out = {k: copy.deepcopy(v) for k, v in prov.items() if k not in ENVIRONMENT_KEYS}
    out["environment"] = ENVIRONMENT
    return out


def environment(prov: dict | None = None) -> dict:
    """The environment of this run: package versions, Python, platform, CPU model and the BLAS
    libraries loaded (``threadpoolctl``: library, kernel, threads, version), and the
    ``OPENBLAS_CORETYPE`` / ``OPENBLAS_NUM_THREADS`` settings. JSON-ready."""
    import platform

    from threadpoolctl import threadpool_info

    prov = provenance() if prov is None else prov
    cpu = cpu_info()[0] or platform.processor() or ""
    blas = [{"library": i.get("internal_api"), "kernel": i.get("architecture"), "threads": i.get("num_threads"),
             "version": i.get("version"), "user_api": i.get("user_api")} for i in threadpool_info()]
    return {"inputs_sha256": prov.get("inputs_sha256"), "command": prov.get("command"),
            "packages": prov.get("packages", package_versions()),
            "python": prov.get("python", ".".join(map(str, sys.version_info[:3]))),
            "platform": {"system": platform.system(), "machine": platform.machine(), "cpu": cpu,
                         "cores": os.cpu_count()},
            "blas": sorted(blas, key=lambda b: json_key(b)),
            "settings": {k: os.environ.get(k) for k in ("OPENBLAS_CORETYPE", "OPENBLAS_NUM_THREADS")
                         if os.environ.get(k) is not None}}


def cpu_info() -> tuple[str, frozenset]:
    """``(model name, instruction-set flags)`` of the first CPU in ``/proc/cpuinfo`` (``("",
    frozenset())`` where there is none: not Linux)."""
    model, flags = "", frozenset()
    try:
        for line in Path("/proc/cpuinfo").read_text(encoding="utf-8", errors="replace").splitlines():
            key, _, value = line.partition(":")
            if key.strip().lower() == "model name" and not model:
                model = value.strip()
            elif key.strip().lower() == "flags" and not flags:
                flags = frozenset(value.split())
    except OSError:
        pass
    return model, flags


def json_key(d: dict) -> str:
    return "|".join(f"{k}={d[k]}" for k in sorted(d))
