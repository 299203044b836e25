"""Typed access to the physical inputs in ``data/*.toml`` (floor 1 of the pipeline).

Every number that is not a law of physics lives in ``data/`` as one entry per key::

    [ball]
    mass = { value = 0.0577, unit = "kg", origin = "literature", source = "ITF Rules, App. I: 56.0-59.4 g (midpoint)" }

``origin`` is one of ``paper`` (stated in Youn's paper), ``literature`` (a cited measurement) or
``assumption`` (our documented choice); ``source`` says where it comes from. Values may be numbers,
arrays of numbers, or strings (then ``unit = "-"``).

Stages never read files: they take the typed values this module returns. A missing key, a wrong
unit, a wrong shape or an out-of-range value raises :class:`~servelib.errors.DataFileError` naming
the file and the key.
"""

from __future__ import annotations

import difflib
import os
import tomllib
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path

import numpy as np

from servelib.errors import DataFileError

ORIGINS = ("paper", "literature", "assumption")
#: The repository's data folder: the keys its files hold are the keys a data folder may hold
#: (:func:`check_keys`).
REPOSITORY_DATA = Path(__file__).resolve().parent.parent / "data"
#: Tables whose keys the code enumerates (a convention, a set of candidate limits, an uncertain
#: input): a data folder may add keys below them.
OPEN_PREFIXES = {"kinematics": ("convention.",), "ik": ("limits.",), "uncertainty": ("inputs.",)}
#: Optional descriptors of a measured value (``data/literature.toml``): the instant it was taken at
#: (:data:`EVENTS`), the group of subjects (:data:`GROUPS`), the frame and the sign convention.
DESCRIPTORS = ("event", "group", "frame", "sign")
EVENTS = ("MER", "impact", "peak before impact", "peak of one sign")
GROUPS = ("men", "women", "pooled")
#: Files in ``data/`` that are not physical inputs (the claims ledger's own schema).
NON_PARAMETER_FILES = ("claims.toml", "replication.toml")
#: The tables of each data file ``data/<name>.toml`` (its top level). A table not listed here, such
#: as a misspelled ``[ball2]``, is refused by :func:`load` with a :class:`DataFileError` naming the
#: file and the table, rather than silently never read; a new table is declared here with the code
#: that reads it.
TABLES = {
    "aero": ("model", "robinson2018", "constant", "spin_decay", "integrator", "aim", "physics", "paper_fit",
             "limits"),
    "ball": ("ball", "air", "gravity", "limits"),
    "body": ("subject", "de_leva", "de_leva_female", "player", "lumping", "racket", "gravity"),
    "court": ("court", "net", "rules"),
    "ik": ("objective", "fixed", "hip", "tolerance", "starts", "limits"),
    "impact": ("restitution", "friction", "ball_model", "incoming"),
    "kinematics": ("frames", "lengths", "convention", "default", "drawing"),
    "laws": ("window", "spline", "limits", "effort", "torque", "qp", "daqp", "osqp", "clarabel", "plausibility",
             "events", "predictive"),
    "literature": ("fleisig2003", "elliott2003", "reid2007", "wrist_strength"),
    "paper": ("serve", "targets", "figure1", "claims"),
    "pipeline": ("sampling", "recipe", "replay"),
    "serve": ("request", "targets", "plausibility", "limits", "squad"),
    "trajectory": ("preparation", "joints", "swing_time", "evaluation", "physiology"),
    "uncertainty": ("inputs", "study"),
    # every chain file of data/chains/ (servelib.kinematics, ik, trajectory, laws, hipdrive, anatomy)
    "chains": ("chain", "axes", "lengths", "joint", "limits", "ik", "grip", "preparation", "joints", "physiology",
               "caps", "torque", "sequence", "hip_drive", "anatomy", "presentation", "actuators"),
}


def tables_of(name: str) -> tuple[str, ...] | None:
    """The declared top-level tables of ``data/<name>.toml`` (:data:`TABLES`; a chain file
    ``chains/<chain>`` has those of ``"chains"``), ``None`` for an undeclared file."""
    folder, _, _ = name.rpartition("/")
    return TABLES.get(folder or name)


def data_dir() -> Path:
    """The folder holding the data files: ``$SERVELIB_DATA`` if set, else ``<repo>/data``."""
    env = os.environ.get("SERVELIB_DATA")
    return Path(env) if env else Path(__file__).resolve().parent.parent / "data"


@dataclass(frozen=True)
class Entry:
    """One documented input: its value, unit, origin (paper / literature / assumption) and source."""

    key: str
    value: object
    unit: str
    origin: str
    source: str
    #: :data:`DESCRIPTORS` the entry names (``{"event": "MER", "group": "men", ...}``), else empty.
    descriptors: dict = field(default_factory=dict)


class DataFile:
    """A parsed ``data/*.toml`` file: flat ``"table.key"`` -> :class:`Entry`, with typed getters."""

    def __init__(self, path: Path, entries: dict[str, Entry]):
        self.path = Path(path)
        self.entries = entries

    def __contains__(self, key: str) -> bool:
        return key in self.entries

    def _entry(self, key: str, unit: str) -> Entry:
        if key not in self.entries:
            raise DataFileError(f"{self.path.name}: missing key '{key}'")
        e = self.entries[key]
        if e.unit != unit:
            raise DataFileError(f"{self.path.name}: key '{key}' has unit '{e.unit}', expected '{unit}'")
        return e

    def number(self, key: str, unit: str, lo: float | None = None, hi: float | None = None, *,
               lo_open: bool = False) -> float:
        """The scalar at ``key`` in ``unit``, checked to lie in ``[lo, hi]`` (``(lo, hi]`` with
        ``lo_open``, e.g. a length that must be positive)."""
        e = self._entry(key, unit)
        if isinstance(e.value, bool) or not isinstance(e.value, (int, float)):
            raise DataFileError(f"{self.path.name}: key '{key}' must be a number, got {e.value!r}")
        v = float(e.value)
        below = lo is not None and (v <= lo if lo_open else v < lo)
        if not np.isfinite(v) or below or (hi is not None and v > hi):
            raise DataFileError(
                f"{self.path.name}: key '{key}' = {v:g} {unit} is outside the allowed range "
                f"{'(' if lo_open else '['}{'-inf' if lo is None else lo}, {'inf' if hi is None else hi}] {unit}")
        return v

    def integer(self, key: str, unit: str, lo: int | None = None, hi: int | None = None) -> int:
        """The integer at ``key`` (a count, an index, a seed), in ``[lo, hi]``: ``3.7`` or ``3.0``
        is a :class:`DataFileError`, not a truncated 3."""
        e = self._entry(key, unit)
        if isinstance(e.value, bool) or not isinstance(e.value, int):
            raise DataFileError(f"{self.path.name}: key '{key}' must be an integer, got {e.value!r}")
        self.number(key, unit, lo, hi)
        return int(e.value)

    def int_array(self, key: str, unit: str, shape: tuple, lo: int | None = None, hi: int | None = None) -> np.ndarray:
        """An array of integers (joint numbers, ...) at ``key``, exactly ``shape``, in ``[lo, hi]``."""
        e = self._entry(key, unit)
        flat = np.asarray(e.value, dtype=object).ravel() if isinstance(e.value, list) else None
        if flat is None or any(isinstance(x, bool) or not isinstance(x, int) for x in flat):
            raise DataFileError(f"{self.path.name}: key '{key}' must be a list of integers, got {e.value!r}")
        return self.array(key, unit, shape, lo, hi).astype(int)

    def array(self, key: str, unit: str, shape: tuple, lo: float | None = None,
              hi: float | None = None) -> np.ndarray:
        """The array at ``key`` in ``unit`` with exactly ``shape``, every element in ``[lo, hi]``."""
        e = self._entry(key, unit)
        try:
            arr = np.asarray(e.value, dtype=float)
        except (TypeError, ValueError) as exc:
            raise DataFileError(f"{self.path.name}: key '{key}' must be numeric, got {e.value!r}") from exc
        if arr.shape != tuple(shape):
            raise DataFileError(f"{self.path.name}: key '{key}' must have shape {tuple(shape)}, got {arr.shape}")
        bad = ~np.isfinite(arr)
        if lo is not None:
            bad |= arr < lo
        if hi is not None:
            bad |= arr > hi
        if bad.any():
            raise DataFileError(
                f"{self.path.name}: key '{key}' has values outside the allowed range "
                f"[{'-inf' if lo is None else lo}, {'inf' if hi is None else hi}] {unit}: {arr[bad]}")
        arr.setflags(write=False)
        return arr

    def string(self, key: str, allowed: tuple[str, ...] | None = None) -> str:
        """The string at ``key`` (unit ``"-"``), checked against ``allowed``."""
        e = self._entry(key, "-")
        if not isinstance(e.value, str):
            raise DataFileError(f"{self.path.name}: key '{key}' must be a string, got {e.value!r}")
        if allowed is not None and e.value not in allowed:
            raise DataFileError(f"{self.path.name}: key '{key}' = '{e.value}' is not one of {allowed}")
        return e.value

    def descriptor(self, key: str, name: str) -> str:
        """The descriptor ``name`` (:data:`DESCRIPTORS`) of the entry at ``key``; a
        :class:`DataFileError` naming the key when the entry lacks it."""
        if key not in self.entries:
            raise DataFileError(f"{self.path.name}: missing key '{key}'")
        d = self.entries[key].descriptors
        if name not in d:
            raise DataFileError(f"{self.path.name}: key '{key}' must name its {name} ({', '.join(DESCRIPTORS)})")
        return d[name]

    def keys(self, prefix: str = "") -> list[str]:
        """Keys below ``prefix`` (``"ball."`` etc.), in file order."""
        return [k for k in self.entries if k.startswith(prefix)]


def _flatten(table: dict, path: Path, prefix: str = "") -> dict[str, Entry]:
    out: dict[str, Entry] = {}
    for name, item in table.items():
        key = f"{prefix}{name}"
        if not isinstance(item, dict):
            raise DataFileError(f"{path.name}: key '{key}' must be a table with value, unit, origin, source")
        if "value" in item:
            missing = {"value", "unit", "origin", "source"} - set(item)
            if missing:
                raise DataFileError(f"{path.name}: key '{key}' lacks {sorted(missing)}")
            extra = set(item) - {"value", "unit", "origin", "source", *DESCRIPTORS}
            if extra:
                raise DataFileError(f"{path.name}: key '{key}' has unknown fields {sorted(extra)}")
            desc = {k: item[k] for k in DESCRIPTORS if k in item}
            if any(not isinstance(v, str) or not v.strip() for v in desc.values()):
                raise DataFileError(f"{path.name}: key '{key}': {', '.join(DESCRIPTORS)} must be non-empty strings")
            if desc.get("event", EVENTS[0]) not in EVENTS:
                raise DataFileError(f"{path.name}: key '{key}' has event '{desc['event']}', expected one of {EVENTS}")
            if desc.get("group", GROUPS[0]) not in GROUPS:
                raise DataFileError(f"{path.name}: key '{key}' has group '{desc['group']}', expected one of {GROUPS}")
            if item["origin"] not in ORIGINS:
                raise DataFileError(f"{path.name}: key '{key}' has origin '{item['origin']}', expected one of {ORIGINS}")
            if not str(item["source"]).strip():
                raise DataFileError(f"{path.name}: key '{key}' has an empty source")
            out[key] = Entry(key, item["value"], str(item["unit"]), item["origin"], str(item["source"]), desc)
        else:
            out.update(_flatten(item, path, key + "."))
    return out


def read_toml(path: str | os.PathLike, what: str = "data file") -> tuple[dict, str]:
    """``(parsed table, text)`` of the TOML file ``path`` (UTF-8); a missing file or malformed TOML
    raises :class:`DataFileError` naming the file (``what``: how the message calls it)."""
    path = Path(path)
    try:
        text = path.read_bytes().decode("utf-8")
        return tomllib.loads(text), text
    except FileNotFoundError as exc:
        raise DataFileError(f"{path}: {what} not found") from exc
    except UnicodeDecodeError as exc:
        raise DataFileError(f"{path.name}: not UTF-8 text (byte {exc.start}: {exc.reason}); a {what} "
                            "is UTF-8 TOML") from exc
    except tomllib.TOMLDecodeError as exc:
        raise DataFileError(f"{path.name}: malformed TOML: {exc}") from exc
    except OSError as exc:  # a folder, no permission, an I/O error
        raise DataFileError(f"{path}: cannot read the {what}: {exc.strerror or exc}") from exc


def check_tables(raw: dict, path: Path, known: tuple[str, ...]) -> None:
    """:class:`DataFileError` naming ``path`` and the first top-level table of ``raw`` that is not
    in ``known`` (with the closest known name, if any)."""
    for name in raw:
        if name not in known:
            close = difflib.get_close_matches(name, known, n=1)
            hint = f" (did you mean [{close[0]}]?)" if close else ""
            raise DataFileError(f"{path.name}: unknown table [{name}]{hint}; the tables of {path.name} are "
                                f"{', '.join(known)}")


def read_data_file(path: str | os.PathLike, tables: tuple[str, ...] | None = None) -> DataFile:
    """Parse and validate one data file (any path); with ``tables``, its top-level tables must be
    among them (:func:`check_tables`). Raises :class:`DataFileError` on any defect."""
    path = Path(path)
    raw, _ = read_toml(path)
    if tables is not None:
        check_tables(raw, path, tables)
    return DataFile(path, _flatten(raw, path))


@lru_cache(maxsize=None)
def _load_cached(path: str, mtime_ns: int, size: int, name: str) -> DataFile:
    d = read_data_file(path, tables_of(name))
    reference = REPOSITORY_DATA / f"{name}.toml"
    # a chain file's keys are its joints and bodies: the chain reader checks them (numbering, axes)
    if not name.startswith("chains/") and Path(path).resolve() != reference.resolve() and reference.is_file():
        check_keys(d, read_data_file(reference).entries, OPEN_PREFIXES.get(name, ()))
    return d


def check_keys(d: DataFile, known, open_prefixes: tuple[str, ...] = ()) -> None:
    """:class:`DataFileError` naming the first key of ``d`` that is not in ``known`` (the keys of
    the repository's file of the same name) nor below one of ``open_prefixes`` (tables whose keys
    the code enumerates, so a user may add to them), with the closest known key."""
    for key in d.entries:
        if key in known or key.startswith(open_prefixes):
            continue
        close = difflib.get_close_matches(key, list(known), n=1)
        hint = f" (did you mean '{close[0]}'?)" if close else ""
        raise DataFileError(f"{d.path.name}: unknown key '{key}'{hint}: no code reads it; the keys of "
                            f"{d.path.name} are those of the repository's data/{d.path.name}"
                            + (f" and any below {', '.join(open_prefixes)}" if open_prefixes else ""))


def load(name: str) -> DataFile:
    """Load ``data/<name>.toml`` (cached while the file is unchanged); its tables are checked
    against :data:`TABLES`."""
    path = data_dir() / f"{name}.toml"
    try:
        st = path.stat()
    except OSError as exc:
        raise DataFileError(f"{path}: data file not found") from exc
    if not path.is_file():
        raise DataFileError(f"{path}: not a file (a data file is UTF-8 TOML)")
    return _load_cached(str(path), st.st_mtime_ns, st.st_size, name)


def all_entries() -> list[tuple[str, Entry]]:
    """Every entry of every data file, as ``(file stem, entry)``: the assumptions table's input."""
    rows = []
    for p in sorted(data_dir().glob("*.toml")):
        if p.name in NON_PARAMETER_FILES:
            continue
        rows.extend((p.stem, e) for e in read_data_file(p, TABLES.get(p.stem)).entries.values())
    return rows
