"""How precisely a committed number is written, and how far a regenerated one may move (floor 1).

``data/replication.toml`` declares families of numbers (patterns on where a number stands, the
significant digits written, a tolerance with its reason, and how two values are compared). This
module reads it once (:meth:`Precision.from_data`) and provides the verbs every writer and
``servelib check`` share:

* :func:`round_sig` / :func:`snap` - a number to its written digits; an array to a grid of one
  unit of its last written digit relative to its largest magnitude (so round-off below that grid
  never reaches a committed byte);
* :meth:`Precision.written` / :meth:`Precision.round_tree` - the JSON value of a number (a bound
  string ``"< 1e-12"`` for round-off) and of a whole results object;
* :meth:`Family.agree` - the verdict of one committed / regenerated pair.

A number's *path* is the dotted location of the number (``serves.flat.q_final_deg``,
``table1.theta_1``, ``laws.trunk_peak (N m)``, ``series.flat.tau``, ``figure.torque7``).
"""

from __future__ import annotations

import fnmatch
import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from servelib.errors import DataFileError
from servelib.params import data_dir, read_toml

COMPARES = ("number", "bound", "exact", "report")
_FIELDS = {"name", "paths", "digits", "abs", "rel", "compare", "unit", "reason"}
BOUND_PREFIX = "< "


@dataclass(frozen=True)
class Family:
    """One family of ``data/replication.toml`` (fields as documented there)."""

    name: str
    paths: tuple
    digits: int
    abs: float
    rel: float
    compare: str
    unit: str
    reason: str

    def matches(self, path: str) -> bool:
        return any(fnmatch.fnmatchcase(path, p) for p in self.paths)

    def tolerance(self, committed: float) -> float:
        """``abs + rel * |committed|``."""
        return self.abs + self.rel * abs(committed)

    def written(self, x):
        """The value as written: a bound string for round-off, else :func:`round_sig`."""
        if isinstance(x, bool) or not isinstance(x, (int, float, np.floating, np.integer)):
            return x
        if isinstance(x, (int, np.integer)):
            return int(x)
        x = float(x)
        if self.compare == "bound" and math.isfinite(x) and abs(x) <= self.abs:
            return bound_text(self.abs)
        return round_sig(x, self.digits)

    def agree(self, committed, regenerated) -> tuple[bool, float | None, float | None]:
        """``(agrees, |difference|, tolerance)`` of one pair (``None`` where not numeric)."""
        if self.compare == "report":
            d = _diff(committed, regenerated)
            return True, d, None
        if self.compare == "exact" or not (_numeric(committed) and _numeric(regenerated)):
            if self.compare == "bound" and _is_bound(committed) and _is_bound(regenerated):
                return committed == regenerated, None, self.abs
            return committed == regenerated, None, None
        c, r = float(committed), float(regenerated)
        if math.isnan(c) or math.isnan(r):
            return math.isnan(c) and math.isnan(r), None, None
        d, tol = abs(r - c), self.tolerance(c)
        return d <= tol * (1.0 + 1e-9), d, tol


def bound_text(bound: float) -> str:
    """``"< 1e-12"``: how a round-off value is written."""
    return f"{BOUND_PREFIX}{bound:.0e}".replace("e-0", "e-").replace("e+0", "e+")


def _is_bound(v) -> bool:
    return isinstance(v, str) and v.startswith(BOUND_PREFIX)


def _numeric(v) -> bool:
    return isinstance(v, (int, float, np.floating, np.integer)) and not isinstance(v, bool)


def _diff(a, b):
    return abs(float(b) - float(a)) if _numeric(a) and _numeric(b) else None


def round_sig(x: float, digits: int) -> float:
    """``x`` rounded to ``digits`` significant digits (0, inf and nan unchanged)."""
    if x == 0 or not math.isfinite(x):
        return float(x)
    return float(f"{x:.{digits - 1}e}")


def snap(a, digits: int) -> np.ndarray:
    """``a`` on a grid of ``10**(e - digits + 1)`` where ``10**e`` is the decade of its largest
    finite magnitude: the array written with ``digits`` significant digits relative to its scale.
    Entries below the grid (round-off zeros) become exactly 0."""
    a = np.asarray(a, dtype=float)
    fin = np.abs(a[np.isfinite(a)])
    if fin.size == 0 or fin.max() == 0:
        return a.copy()
    k = math.floor(math.log10(fin.max())) - digits + 1
    if k < 0:   # divide by the exact power of ten: each entry is the float nearest its decimal
        scale = 10.0 ** -k
        out = np.round(a * scale) / scale
    else:
        scale = 10.0 ** k
        out = np.round(a / scale) * scale
    return out + 0.0  # no negative zeros


@dataclass(frozen=True)
class Precision:
    """The families of ``data/replication.toml``, first match wins."""

    families: tuple

    @classmethod
    def from_data(cls) -> "Precision":
        path = data_dir() / "replication.toml"
        st = path.stat() if path.is_file() else None
        return _load(str(path), None if st is None else st.st_mtime_ns)

    def family(self, path: str) -> Family:
        for f in self.families:
            if f.matches(path):
                return f
        raise DataFileError(f"replication.toml: no family matches {path!r} (the last family must match '*')")

    def written(self, path: str, x):
        return self.family(path).written(x)

    def round_tree(self, obj, path: str = ""):
        """A copy of a JSON-ready object with every number written at its family's digits."""
        if isinstance(obj, dict):
            return {k: self.round_tree(v, f"{path}.{k}" if path else str(k)) for k, v in obj.items()}
        if isinstance(obj, (list, tuple)):
            fam = self.family(path)
            return [self._round_item(fam, v, path) for v in obj]
        return self.family(path).written(obj)

    def _round_item(self, fam, v, path):
        if isinstance(v, (dict, list, tuple)):
            return self.round_tree(v, path)
        return fam.written(v)


def roundoff_bound() -> float:
    """The bound below which a residual is round-off: ``abs`` of the first ``compare = "bound"``
    family of ``data/replication.toml``."""
    for f in Precision.from_data().families:
        if f.compare == "bound":
            return f.abs
    raise DataFileError("replication.toml: no family with compare = 'bound' (the round-off bound)")


@lru_cache(maxsize=8)
def _load(path: str, mtime) -> Precision:
    raw, _ = read_toml(path, "replication settings")
    fams = raw.get("family")
    extra = set(raw) - {"family"}
    if extra:
        raise DataFileError(f"replication.toml: unknown top-level keys {sorted(extra)} (only [[family]])")
    if not isinstance(fams, list) or not fams:
        raise DataFileError("replication.toml: needs at least one [[family]]")
    out = []
    for i, f in enumerate(fams):
        name = f.get("name", f"#{i + 1}")
        missing, unknown = _FIELDS - set(f), set(f) - _FIELDS
        if missing or unknown:
            raise DataFileError(f"replication.toml: family {name!r} lacks {sorted(missing)} / has unknown "
                                f"fields {sorted(unknown)}")
        if f["compare"] not in COMPARES:
            raise DataFileError(f"replication.toml: family {name!r} compare must be one of {COMPARES}, "
                                f"got {f['compare']!r}")
        digits = f["digits"]
        if not isinstance(digits, int) or not 1 <= digits <= 17:
            raise DataFileError(f"replication.toml: family {name!r} digits must be an integer in 1..17, got {digits!r}")
        tol = {k: f[k] for k in ("abs", "rel")}
        if any(not isinstance(v, (int, float)) or not math.isfinite(v) or v < 0 for v in tol.values()):
            raise DataFileError(f"replication.toml: family {name!r} abs and rel must be finite and >= 0, got {tol}")
        if f["compare"] == "number" and 0 < f["rel"] < 10.0 ** (1 - digits):
            raise DataFileError(f"replication.toml: family {name!r} rel {f['rel']:g} is finer than one unit of "
                                f"its last written digit ({10.0 ** (1 - digits):g} at {digits} digits): "
                                f"write more digits or widen rel")
        if not str(f["reason"]).strip() or not isinstance(f["paths"], list) or not f["paths"]:
            raise DataFileError(f"replication.toml: family {name!r} needs a reason and a non-empty paths list")
        out.append(Family(str(name), tuple(map(str, f["paths"])), digits, float(f["abs"]), float(f["rel"]),
                          f["compare"], str(f["unit"]), str(f["reason"])))
    if "*" not in out[-1].paths:
        raise DataFileError("replication.toml: the last family must match every path ('*')")
    return Precision(tuple(out))
