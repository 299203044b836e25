"""The claims ledger (floor 5, artifacts): each statement of the paper, checked against our results.

``data/claims.toml`` lists every numeric or testable statement of the paper (schema in its header):
where it is, the published value (a key of ``data/paper.toml``), how it is checked, the threshold,
the status we expect and why. :func:`evaluate_claims` applies the checks to a results dict (the
content of ``paper/results.json``, schema in ``paper/README.md``); :func:`write_claims` writes
``paper/claims.md``: the claims table and the table of every assumed or literature input of
``data/*.toml``.

The torque and angle statements of Sec. 5 (Sec. 5.3 and its text on Figs. 6-9, with
their summary in Sec. 6) and the swing-path statements of Sec. 4.3 are judged here and only here:
one predicate per statement (``PREDICATES``), its measure in its docstring and in the claim's
reason, its threshold (the claim's ``tolerance``, compared as ``PREDICATE_OPS`` says) and windows
in ``data/claims.toml`` with the argument for them.

Statuses (``STATUSES``)
-----------------------
``reproduced``
    The check passes and nothing in the pipeline forces it to.
``holds by construction``
    The check passes, but an input or a constraint of the pipeline enforces the statement (the
    claim's ``enforced_by`` names it: the prescribed launch speeds, the frozen theta_11 / theta_12,
    the face normal imposed by the IK, T clipped to the paper's interval, the KKT equality); the
    row confirms the implementation, not the paper.
``within 1°``
    A ``close`` check with ``near_tolerance`` (Table 1): missed ``tolerance`` (half the printed
    digit) but the angle is within 1 deg of the published one.
``differs``
    The check fails (we regenerate something else); the row shows by how much.
``not reproducible``
    The results lack the quantity.

Nothing here recomputes physics: the checks read arrays the pipeline computed and reduce them
(differences, ranges, means, ratios). Angles: the results give ``q`` in rad and the ``*_deg`` keys
in degrees; the predicates report degrees.

Results keys read (``results["serves"][serve]``; ``s = t / T``)
------------------------------------------------------------------
``launch_velocity.paper``, ``launch_velocity.physics`` (3,) m/s; ``landing_point`` (3,) m;
``legal`` bool; ``q_final_deg`` (12,) deg; ``normal_dot`` 1; ``T`` s; ``kkt_residual`` m/s;
``kkt_residual_sweep.residual`` (nT,) m/s; ``racket_velocity`` (3,) m/s;
``angle_normal_racket_deg`` deg (angle(n, v_racket)); ``head_path.torso_axis_distance``,
``head_path.height_above_shoulder``, ``head_path.lateral`` (N,) m; ``t`` (N,) s; ``q`` (N, 12)
rad; ``tau``, ``tau_in``, ``tau_g`` (N, 12) N m.
"""

from __future__ import annotations

import dataclasses
import os
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from servelib.precision import bound_text, roundoff_bound
from servelib.aero import SERVES as _SERVES
from servelib.errors import DataFileError, InputError
from servelib.io import atomic_write_text
from servelib.kinematics import N_JOINTS
from servelib.params import all_entries, data_dir, load, read_toml

#: The status a passing check gets when an input of the pipeline enforces the statement.
BY_CONSTRUCTION = "holds by construction"
#: The status of a ``close`` check with ``near_tolerance``: missed ``tolerance`` but within 1 deg.
WITHIN_1DEG = "within 1°"
STATUSES = ("reproduced", BY_CONSTRUCTION, WITHIN_1DEG, "differs", "not reproducible")
CHECKS = ("close", "at_least", "at_most", "above", "within", "flat", "is_true", "predicate")
_REQUIRED = ("id", "where", "statement", "regenerated", "check", "tolerance", "unit", "expected", "reason")


@dataclass(frozen=True)
class ClaimRow:
    """One evaluated claim (a row of ``paper/claims.md``).

    Attributes
    ----------
    id, where, statement : str
        From ``data/claims.toml`` (templates expanded).
    published, regenerated, tolerance : str
        Formatted for the table (with units); ``regenerated`` includes the deviation;
        ``tolerance`` is the threshold with its comparison and unit (``"abs diff ≤ 0.005 m/s"``,
        ``"> 1"``).
    status : str
        One of :data:`STATUSES` for these results.
    expected : str
        The status ``data/claims.toml`` expects in the results' mode.
    reason : str
        One line.
    value : float or None
        The number the check compared (deviation, ratio, ...), ``None`` when not computable.
    detail : str
        What qualifies the status in the table (``"within half the printed digit, 0.005 deg"``,
        ``"by 29.17 deg"``, the enforcing input); may be empty.
    """

    id: str
    where: str
    statement: str
    published: str
    regenerated: str
    tolerance: str
    status: str
    expected: str
    reason: str
    value: float | None = None
    detail: str = ""

    @property
    def as_expected(self) -> bool:
        return self.status == self.expected

    @property
    def verdict(self) -> str:
        """The status with its qualifier, as the table prints it."""
        return f"{self.status} ({self.detail})" if self.detail else self.status


# --------------------------------------------------------------------------------------------
# Loading and expanding data/claims.toml
# --------------------------------------------------------------------------------------------
def _subst(v, serve: str | None, j: int | None):
    if isinstance(v, str):
        if serve is not None:
            v = v.replace("{serve}", serve)
        if j is not None:
            v = v.replace("{j}", str(j))
        return v
    if isinstance(v, list):
        return [_subst(x, serve, j) for x in v]
    return v


def _expand(group: dict) -> list[dict]:
    serves = group.get("serves", [None]) if "{serve}" in group["id"] else [None]
    jr = group.get("joint_range")
    joints = list(range(int(jr[0]), int(jr[1]) + 1)) if jr else [None]
    out = []
    for s in serves:
        for j in joints:
            c = {k: _subst(v, s, j) for k, v in group.items()
                 if k not in ("expected_by_joint", "expected_by_serve", "expected_by_id", "joint_range")}
            if s is not None:
                c["serves"] = [s]
                c["expected"] = group.get("expected_by_serve", {}).get(s, c["expected"])
                c["expected_by_mode"] = {m: (v.get(s, c["expected"]) if isinstance(v, dict) else v)
                                         for m, v in group.get("expected_by_mode", {}).items()}
            if j is not None:
                c["joint"] = j
                c["expected"] = group.get("expected_by_joint", {}).get(str(j), c["expected"])
            by_id = group.get("expected_by_id", {}).get(c["id"])
            if isinstance(by_id, str):  # the most specific override: every mode
                c["expected"], c["expected_by_mode"] = by_id, {}
            elif isinstance(by_id, dict):
                c["expected_by_mode"] = {**c.get("expected_by_mode", {}), **by_id}
            out.append(c)
    return out


#: Predicates reading ``window`` and how many [s0, s1] ranges of s = t/T they need.
_WINDOWS = {"torque_plateau": 1, "torque_sign_reversal": 2, "torque_small_then_rising": 2}
#: Predicates that compare one joint (``joints`` of length 1, or a group's ``{j}``).
_ONE_JOINT = ("torque_plateau", "torque_sign_reversal", "torque_small_then_rising", "profiles_similar",
              "profiles_differ", "angle_profiles_similar", "angle_increases")


def _check_ranked_fields(fname: str, c: dict) -> None:
    name = c["id"]
    serves = c.get("serves", [])
    against = c.get("against", [s for s in _SERVES if s not in serves])
    problems = []
    if len(serves) != 1 or serves[0] not in _SERVES:
        problems.append(f"serves = one of {list(_SERVES)}, got {serves!r}")
    if not isinstance(c.get("quantity"), str) or not c.get("quantity"):
        problems.append("quantity = a results key under serves.<serve>")
    if c.get("measure") not in MEASURES:
        problems.append(f"measure = one of {sorted(MEASURES)}, got {c.get('measure')!r}")
    if c.get("compare") not in ("ratio", "difference"):
        problems.append(f"compare = 'ratio' or 'difference', got {c.get('compare')!r}")
    if not isinstance(c.get("quantity_unit"), str):
        problems.append("quantity_unit = the unit of the measured quantity")
    elif c.get("compare") == "ratio" and c["unit"] != "1":
        problems.append(f"unit = '1' for a ratio, got {c['unit']!r}")
    elif c.get("compare") == "difference" and c["unit"] != c["quantity_unit"]:
        problems.append(f"unit = quantity_unit ({c['quantity_unit']!r}) for a difference, got {c['unit']!r}")
    if not against or not all(s in _SERVES and s not in serves for s in against):
        problems.append(f"against = other serves of {list(_SERVES)}, got {against!r}")
    if problems:
        raise DataFileError(f"{fname}: claim '{name}' (ranked_first) needs " + "; ".join(problems))


def _check_predicate_fields(fname: str, c: dict) -> None:
    name, pred = c["id"], c["regenerated"]
    if pred == "ranked_first":
        _check_ranked_fields(fname, c)
        return
    ranged = "joint_range" in c
    joints = list(range(int(c["joint_range"][0]), int(c["joint_range"][1]) + 1)) if ranged else c.get("joints", [])
    if not joints or not all(isinstance(j, int) and 1 <= j <= N_JOINTS for j in joints):
        raise DataFileError(f"{fname}: claim '{name}' needs joints (paper numbers 1..{N_JOINTS}) or a joint_range, "
                            f"got {joints}")
    if pred in _ONE_JOINT and not ranged and len(joints) != 1:
        raise DataFileError(f"{fname}: claim '{name}' ({pred}) takes exactly one joint, got {joints}")
    n = _WINDOWS.get(pred, 0)
    if n:
        w = c.get("window")
        ok = (isinstance(w, list) and len(w) == n and all(
            isinstance(x, list) and len(x) == 2 and 0.0 <= x[0] < x[1] <= 1.0 for x in w))
        if not ok:
            raise DataFileError(f"{fname}: claim '{name}' ({pred}) needs window = {n} ranges [s0, s1] "
                                f"with 0 <= s0 < s1 <= 1, got {w!r}")


def _expectations(claim: dict) -> list[str]:
    """Every status an expanded claim expects (its ``expected`` and per-mode overrides)."""
    out = [claim["expected"]]
    for v in claim.get("expected_by_mode", {}).values():
        out += list(v.values()) if isinstance(v, dict) else [v]
    return out


def _check_status_fields(fname: str, claim: dict) -> None:
    """The expected statuses fit the claim: ``holds by construction`` needs ``enforced_by`` (and an
    enforced claim is never merely ``reproduced``); ``within 1°`` needs ``near_tolerance``."""
    name, exp = claim["id"], _expectations(claim)
    enforced = claim.get("enforced_by")
    if enforced is not None and (not isinstance(enforced, str) or not enforced.strip()):
        raise DataFileError(f"{fname}: claim '{name}' has enforced_by {enforced!r}, expected a non-empty text "
                            "naming the input or constraint that enforces it")
    if BY_CONSTRUCTION in exp and not enforced:
        raise DataFileError(f"{fname}: claim '{name}' expects '{BY_CONSTRUCTION}' but names no enforced_by")
    if enforced and "reproduced" in exp:
        raise DataFileError(f"{fname}: claim '{name}' has enforced_by, so a pass is '{BY_CONSTRUCTION}', "
                            "not 'reproduced'")
    near = claim.get("near_tolerance")
    if near is not None:
        if claim["check"] != "close" or claim["unit"] != "deg" or float(near) != 1.0 \
                or not float(near) > float(claim["tolerance"]):
            raise DataFileError(f"{fname}: claim '{name}': near_tolerance goes with check = 'close', unit = "
                                f"'deg' and the value 1 (> tolerance): the status '{WITHIN_1DEG}' names it; "
                                f"got {near!r} ({claim['check']}, {claim['unit']!r})")
    elif WITHIN_1DEG in exp:
        raise DataFileError(f"{fname}: claim '{name}' expects '{WITHIN_1DEG}' but has no near_tolerance")


def load_claims(path: str | os.PathLike | None = None) -> list[dict]:
    """The claims of ``data/claims.toml`` with groups expanded, in file order.

    Raises :class:`~servelib.errors.DataFileError` naming the claim on a missing field, an
    unknown check or status, a duplicate id, a published key absent from ``data/paper.toml``,
    predicate fields that do not fit the predicate, or expected statuses that do not fit the
    claim (:func:`_check_status_fields`).
    """
    path = Path(path) if path is not None else data_dir() / "claims.toml"
    raw, text = read_toml(path, "claims file")
    unknown = set(raw) - {"claim", "group"}
    if unknown:
        raise DataFileError(f"{path.name}: unknown top-level tables {sorted(unknown)} (only [[claim]], [[group]])")
    # Keep the file's order of [[claim]] and [[group]] entries (tomllib keeps each array's order).
    order = re.findall(r"^\[\[(claim|group)\]\]\s*$", text, flags=re.M)
    queues = {k: list(raw.get(k, [])) for k in ("claim", "group")}
    if len(order) != sum(map(len, queues.values())):
        raise DataFileError(f"{path.name}: write each [[claim]] / [[group]] header on its own line")
    items = [(kind, queues[kind].pop(0)) for kind in order]
    paper = load("paper")
    out, seen = [], set()
    for kind, c in items:
        name = c.get("id", "?")
        missing = [k for k in _REQUIRED if k not in c]
        if missing:
            raise DataFileError(f"{path.name}: claim '{name}' lacks {missing}")
        if c["check"] not in CHECKS:
            raise DataFileError(f"{path.name}: claim '{name}' has check '{c['check']}', expected one of {CHECKS}")
        by_mode = [x for v in (*c.get("expected_by_mode", {}).values(), *c.get("expected_by_id", {}).values())
                   for x in (v.values() if isinstance(v, dict) else [v])]
        for e in [c["expected"], *c.get("expected_by_joint", {}).values(), *c.get("expected_by_serve", {}).values(),
                  *by_mode, *c.get("expected_by_law", {}).values()]:
            if e not in STATUSES:
                raise DataFileError(f"{path.name}: claim '{name}' expects '{e}', expected one of {STATUSES}")
        if "published" not in c and "published_text" not in c:
            raise DataFileError(f"{path.name}: claim '{name}' needs published (a data/paper.toml key) or published_text")
        if c["check"] == "predicate" and c["regenerated"] not in PREDICATES:
            raise DataFileError(f"{path.name}: claim '{name}' names unknown predicate '{c['regenerated']}', "
                                f"expected one of {sorted(PREDICATES)}")
        if c["check"] == "predicate":
            _check_predicate_fields(path.name, c)
        expanded = _expand(c) if kind == "group" else [dict(c)]
        stray = set(c.get("expected_by_id", {})) - {x["id"] for x in expanded}
        if stray:
            raise DataFileError(f"{path.name}: claim '{name}' has expected_by_id for ids it does not expand to: "
                                f"{sorted(stray)}")
        for claim in expanded:
            keys = claim.get("published", [])
            for k in [keys] if isinstance(keys, str) else keys:
                if k not in paper:
                    raise DataFileError(f"{path.name}: claim '{claim['id']}' publishes '{k}', not a key of paper.toml")
            if claim["id"] in seen:
                raise DataFileError(f"{path.name}: duplicate claim id '{claim['id']}'")
            _check_status_fields(path.name, claim)
            seen.add(claim["id"])
            out.append(claim)
    return out


# --------------------------------------------------------------------------------------------
# Evaluation
# --------------------------------------------------------------------------------------------
class _Missing(Exception):
    pass


def _get(results: dict, path: str):
    norm = path.endswith("|norm")
    cur = results
    for k in path.removesuffix("|norm").split("."):
        if not isinstance(cur, dict) or k not in cur or cur[k] is None:
            raise _Missing(path)
        cur = cur[k]
    return float(np.linalg.norm(np.asarray(cur, dtype=float))) if norm else cur


def _published(claim: dict, paper=None):
    if "published" not in claim:
        return None
    paper = load("paper") if paper is None else paper
    keys = claim["published"]
    vals = [paper.entries[k].value for k in ([keys] if isinstance(keys, str) else keys)]
    v = np.asarray(vals[0] if isinstance(keys, str) else vals, dtype=float)
    if claim.get("index") == "joint":
        v = v[claim["joint"] - 1]
    return v


def _num(v) -> str:
    a = np.asarray(v, dtype=float)
    if a.ndim == 0:
        x = float(a)
        if 0 < abs(x) <= roundoff_bound():  # round-off: written as its bound (data/replication.toml)
            return bound_text(roundoff_bound())
        return f"{x:.4g}" if (x == 0 or 1e-3 <= abs(x) < 1e5) else f"{x:.3g}"
    return "(" + ", ".join(_num(x) for x in a.ravel()) + ")"


def _unit(claim: dict) -> str:
    u = claim["unit"]
    return "" if u in ("1", "-") else f" {u}"


def _published_text(claim: dict, pub) -> str:
    if pub is None:
        return claim["published_text"]
    u = _unit(claim).strip()
    if claim["check"] == "within":
        return f"{_num(pub[0])}-{_num(pub[1])} {u}"
    if claim["check"] == "at_least":
        return f"> {_num(pub)} {u}".rstrip()
    txt = f"{_num(pub)} {u}".rstrip()
    return f"{claim['published_text']} ({txt})" if "published_text" in claim else txt


def _signed(x: float) -> str:
    if 0 < abs(x) <= roundoff_bound():
        return f"0 ({_num(x)})"
    return ("+" if x >= 0 else "") + _num(x)


def threshold_text(claim: dict, pub=None) -> str:
    """The claim's threshold as the comparison the check makes, in the claim's unit.

    ``close``: ``abs diff ≤ tol`` (and ``≤ 1 deg: within 1°`` with ``near_tolerance``); ``at_least``:
    ``≥ published - tol``; ``at_most``: ``≤ tol``; ``above``: ``> tol``; ``within``: the widened
    range; ``flat``: ``max and range ≤ tol``; ``is_true``: ``true``; ``predicate``: the predicate's
    comparison (:data:`PREDICATE_OPS`) with ``tol``.
    """
    kind, tol, u = claim["check"], float(claim["tolerance"]), _unit(claim)
    if kind == "close":
        out = f"abs diff ≤ {_num(tol)}{u}"
        if "near_tolerance" in claim:
            out += f"; ≤ {_num(claim['near_tolerance'])}{u}: {WITHIN_1DEG}"
        return out
    if kind == "at_least":
        return f"≥ {_num(float(pub) - tol)}{u}" if pub is not None else f"≥ published - {_num(tol)}{u}"
    if kind == "at_most":
        return f"≤ {_num(tol)}{u}"
    if kind == "above":
        return f"> {_num(tol)}{u}"
    if kind == "within":
        return (f"{_num(float(pub[0]) - tol)} to {_num(float(pub[1]) + tol)}{u}" if pub is not None
                else f"published range ± {_num(tol)}{u}")
    if kind == "flat":
        return f"max and range ≤ {_num(tol)}{u}"
    if kind == "is_true":
        return "true"
    return f"{PREDICATE_OPS[claim['regenerated']]} {_num(tol)}{u}"


#: Outcomes of a check: passes the threshold, misses it but within 1 deg (near_tolerance), fails.
PASS, NEAR, FAIL = "pass", "near", "fail"


def _check_value(claim: dict, reg, pub) -> tuple[float, str, str]:
    """(value compared, regenerated text, outcome PASS / NEAR / FAIL) for the non-predicate checks."""
    kind, tol, u = claim["check"], float(claim["tolerance"]), _unit(claim).strip()
    if kind == "is_true":
        ok = bool(reg)
        return float(ok), "yes" if ok else "no", PASS if ok else FAIL
    r = np.asarray(reg, dtype=float)
    if not np.all(np.isfinite(r)):
        raise _Missing(claim["regenerated"])
    if kind == "close":
        if r.shape != np.shape(pub):
            raise InputError(f"claim {claim['id']}: regenerated shape {r.shape} != published {np.shape(pub)}")
        diff = r - pub
        d = float(np.max(np.abs(diff)))
        text = (f"{_num(r)} {u}; regenerated - published {_signed(float(diff))} {u}" if r.ndim == 0
                else f"{_num(r)} {u}; max abs diff {_num(d)} {u}")
        near = claim.get("near_tolerance")
        outcome = PASS if d <= tol else (NEAR if near is not None and d <= float(near) else FAIL)
        return d, text, outcome
    if kind == "at_least":
        m = float(np.min(r))
        return m, f"{_num(r)}{_unit(claim)}", PASS if m >= float(pub) - tol else FAIL
    if kind == "at_most":
        m = float(np.max(np.abs(r)))
        return m, f"{_num(m)} {u}", PASS if m <= tol else FAIL
    if kind == "above":
        m = float(np.min(r))
        return m, f"{_num(m)} {u}", PASS if m > tol else FAIL
    if kind == "within":
        lo, hi = float(pub[0]), float(pub[1])
        x = float(r)
        return x, f"{_num(x)} {u}", PASS if lo - tol <= x <= hi + tol else FAIL
    if kind == "flat":
        span, m = float(np.ptp(r)), float(np.max(np.abs(r)))
        ok = span <= tol and m <= tol
        return span, f"max {_num(m)}, range {_num(span)} {u} over {r.size} T values", PASS if ok else FAIL
    raise InputError(f"claim {claim['id']}: unknown check {kind!r}")


def _status(claim: dict, outcome: str, value) -> tuple[str, str]:
    """(status, detail) of an evaluated claim (see the module docstring, Statuses)."""
    u = _unit(claim)
    if outcome == PASS:
        if claim.get("enforced_by"):
            return BY_CONSTRUCTION, claim["enforced_by"]
        if claim["check"] == "close":
            basis = claim.get("tolerance_basis")
            return "reproduced", f"within {basis + ', ' if basis else ''}{_num(claim['tolerance'])}{u}"
        return "reproduced", ""
    if outcome == NEAR:
        return WITHIN_1DEG, f"off by {_num(value)}{u}"
    if claim["check"] == "close" and value is not None:
        return "differs", f"by {_num(value)}{u}"
    return "differs", ""


def evaluate_claims(results: dict, claims: list[dict] | None = None) -> list[ClaimRow]:
    """Apply every claim of ``data/claims.toml`` to ``results``.

    Parameters
    ----------
    results : dict
        The results.json-like dict: ``{"mode": str, "provenance": dict, "serves": {serve: {...}}}``
        with the per-serve keys listed in the module docstring (arrays as lists or ndarrays, SI,
        ``q`` in rad, ``*_deg`` in degrees). Missing keys make the claims that need them
        ``not reproducible``; nothing else is required.
    claims : list of dict, optional
        From :func:`load_claims` (default: ``data/claims.toml``).

    Returns
    -------
    list of ClaimRow
        In the order of ``data/claims.toml``.
    """
    if not isinstance(results, dict) or not isinstance(results.get("serves", None), dict):
        raise InputError("results must be a dict with a 'serves' dict (see paper/README.md, results.json)")
    claims = load_claims() if claims is None else claims
    rows = []
    paper = load("paper")
    for c in claims:
        pub = _published(c, paper)
        try:
            if c["check"] == "predicate":
                value, text, ok = PREDICATES[c["regenerated"]](results, c, pub)
                outcome = PASS if ok else FAIL
            else:
                path = c["regenerated"].replace("{serve}", c.get("serves", [""])[0])
                reg = _get(results, path)
                if c.get("index") == "joint":
                    reg = np.asarray(reg, dtype=float).reshape(-1)[c["joint"] - 1]
                value, text, outcome = _check_value(c, reg, pub)
            status, detail = _status(c, outcome, value)
        except _Missing as exc:
            value, text, status, detail = None, f"not in results ({exc})", "not reproducible", ""
        expected = c.get("expected_by_mode", {}).get(results.get("mode"), c["expected"])
        rows.append(ClaimRow(id=c["id"], where=c["where"], statement=c["statement"],
                             published=_published_text(c, pub), regenerated=text, tolerance=threshold_text(c, pub),
                             status=status, expected=expected, reason=c["reason"], value=value, detail=detail))
    return rows


# --------------------------------------------------------------------------------------------
# Predicates: the torque and angle claims of Sec. 5 and the rankings of Secs. 3, 4.3 and 6
# (threshold = the claim's tolerance, compared as PREDICATE_OPS says)
#
# The single home of these claims. Every predicate returns (value, text, passes); the text names the
# measure and gives the number per serve and per joint. Windows are ranges of s = t/T (inclusive).
# Measures shared by several claims:
#   relative spread  nu = (max - min) / max|tau_j| over a window: 0 for a constant torque, 1 for a
#                    torque rising from (or falling to) zero, up to 2 for a symmetric reversal;
#                    "almost constant" and "highly time-varying" are its two ends.
#   profile difference  d = largest pairwise RMS(tau_a - tau_b) / largest RMS(tau_a) of tau_j(t/T)
#                    resampled on s; "very similar" and "differ substantially" are its two ends.
# --------------------------------------------------------------------------------------------
def _swing(results: dict, serve: str) -> dict:
    """``s = t/T`` (N,), ``q`` (N, 12) rad, ``tau``, ``tau_in``, ``tau_g`` (N, 12) N m of a serve."""
    r = _get(results, f"serves.{serve}")
    out = {}
    for k in ("t", "q", "tau", "tau_in", "tau_g"):
        if k not in r or r[k] is None:
            raise _Missing(f"serves.{serve}.{k}")
        out[k] = np.asarray(r[k], dtype=float)
    n = out["t"].size
    for k in ("q", "tau", "tau_in", "tau_g"):
        if out[k].shape != (n, N_JOINTS):
            raise InputError(f"results serves.{serve}.{k} must have shape ({n}, {N_JOINTS}), got {out[k].shape}")
    T = float(r.get("T", out["t"][-1]))
    out["s"] = (out["t"] - out["t"][0]) / (T - out["t"][0])
    return out


def _mask(s, w):
    m = (s >= w[0] - 1e-12) & (s <= w[1] + 1e-12)
    if not np.any(m):
        raise _Missing(f"samples in s in [{w[0]}, {w[1]}]")
    return m


def _joints(claim) -> list[int]:
    """The claim's paper joint numbers: its ``{j}`` (groups with joint_range) or its ``joints``."""
    return [int(claim["joint"])] if "joint" in claim else [int(j) for j in claim["joints"]]


def _win(w) -> str:
    return f"s in [{w[0]:g}, {w[1]:g}]"


def relative_spread(tau) -> float:
    """``(max - min) / max|tau|`` of a torque history (1); 0 for a zero torque."""
    tau = np.asarray(tau, dtype=float)
    peak = float(np.max(np.abs(tau)))
    return float(np.ptp(tau) / peak) if peak > 0 else 0.0


def torque_plateau(results, claim, pub):
    """"Almost constant" torque: relative spread nu of tau_j on ``window[0]`` <= tol.
    Value: nu (1)."""
    (j,), w = _joints(claim), claim["window"][0]
    d = _swing(results, claim["serves"][0])
    tau = d["tau"][_mask(d["s"], w), j - 1]
    nu = relative_spread(tau)
    return nu, (f"relative spread (max-min)/max abs of tau{j} on {_win(w)}: {_num(nu)} (from {_num(tau.min())} "
                f"to {_num(tau.max())} N m)"), nu <= claim["tolerance"]


def torque_sign_reversal(results, claim, pub):
    """Torque that "reverses sign near impact": with m = mean tau_j on ``window[0]`` (before), the
    largest opposite-signed torque on ``window[1]``, r = max(-sign(m) tau_j) / |m|, is > tol.
    Value: r (1; negative when tau_j keeps the sign of m throughout ``window[1]``)."""
    (j,), (w0, w1) = _joints(claim), claim["window"]
    d = _swing(results, claim["serves"][0])
    m = float(np.mean(d["tau"][_mask(d["s"], w0), j - 1]))
    late, s_late = d["tau"][_mask(d["s"], w1), j - 1], d["s"][_mask(d["s"], w1)]
    if m == 0.0:
        return 0.0, f"mean tau{j} on {_win(w0)} is 0: no sign to reverse", False
    opp = -np.sign(m) * late / abs(m)
    r = float(np.max(opp))
    first = s_late[np.flatnonzero(opp > 0)[0]] if np.any(opp > 0) else None
    return r, (f"mean tau{j} on {_win(w0)} {_num(m)} N m; largest opposite-signed tau{j} on {_win(w1)} / abs mean: "
               f"{_num(r)}; " + (f"first reversal at s = {first:.3f}" if first is not None else "no reversal")), \
        r > claim["tolerance"]


def torque_small_then_rising(results, claim, pub):
    """"Small for most of the motion, then rising sharply near impact": max|tau_j| on ``window[0]``
    / max|tau_j| on ``window[1]`` <= tol. Value: that ratio (1)."""
    (j,), (w0, w1) = _joints(claim), claim["window"]
    d = _swing(results, claim["serves"][0])
    tau = np.abs(d["tau"][:, j - 1])
    early, late = float(tau[_mask(d["s"], w0)].max()), float(tau[_mask(d["s"], w1)].max())
    ratio = early / late if late > 0 else float("inf")
    return ratio, (f"max abs tau{j} {_num(early)} N m on {_win(w0)} / {_num(late)} N m on {_win(w1)}: "
                   f"{_num(ratio)}"), ratio <= claim["tolerance"]


def angle_range(results, claim, pub):
    """"Almost unchanged" angles: largest range (max - min, deg) of the listed joint angles over
    the swing <= tol. Value: that range (deg)."""
    d = _swing(results, claim["serves"][0])
    rng = {j: float(np.ptp(np.rad2deg(d["q"][:, j - 1]))) for j in _joints(claim)}
    m = max(rng.values())
    return m, "range over the swing: " + "; ".join(f"theta{j} {_num(v)} deg" for j, v in rng.items()), \
        m <= claim["tolerance"]


def torque_peak_at_least(results, claim, pub):
    """"Substantial" torques: smallest max|tau_j| over the swing among the listed joints >= tol
    (N m). Value: that peak (N m)."""
    d = _swing(results, claim["serves"][0])
    peak = {j: float(np.max(np.abs(d["tau"][:, j - 1]))) for j in _joints(claim)}
    m = min(peak.values())
    return m, "max abs over the swing: " + "; ".join(f"tau{j} {_num(v)} N m" for j, v in peak.items()), \
        m >= claim["tolerance"]


def torque_variation(results, claim, pub):
    """"Highly time-varying" torques: smallest relative spread nu of tau_j over the swing among the
    listed joints >= tol. Value: that nu (1)."""
    d = _swing(results, claim["serves"][0])
    rel = {j: relative_spread(d["tau"][:, j - 1]) for j in _joints(claim)}
    m = min(rel.values())
    return m, "relative spread (max-min)/max abs over the swing: " + "; ".join(
        f"tau{j} {_num(v)}" for j, v in rel.items()), m >= claim["tolerance"]


def _between_serves(results, claim, metric, label):
    target = claim["serves"][0]
    serves = [s for s in ("flat", "slice", "kick") if s in results["serves"]]
    if target not in serves or len(serves) < 2:
        raise _Missing(f"serves.{target} and another serve")
    sw = {s: _swing(results, s) for s in serves}
    worst, parts, ok = float("inf"), [], True
    for j in _joints(claim):
        vals = {s: metric(sw[s]["tau"][:, j - 1]) for s in serves}
        other = max(v for s, v in vals.items() if s != target)
        ratio = vals[target] / other if other > 0 else float("inf")
        worst = min(worst, ratio)
        ok &= ratio > claim["tolerance"]
        parts.append(f"{label} tau{j}: " + ", ".join(f"{s} {_num(v)}" for s, v in vals.items())
                     + f" N m; {target} / largest other {_num(ratio)}")
    return worst, "; ".join(parts), ok


def largest_variation_for(results, claim, pub):
    """The named serve has the largest variation max - min (N m) of tau_j over the swing, for every
    listed joint: its variation / the largest other serve's > tol (1: strictly largest). Value: the
    smallest ratio (1)."""
    return _between_serves(results, claim, np.ptp, "max-min of")


def largest_peak_for(results, claim, pub):
    """The named serve has the largest max|tau_j| (N m) over the swing, for every listed joint:
    ratio to the largest other serve's > tol (1: strictly largest). Value: the smallest ratio (1)."""
    return _between_serves(results, claim, lambda x: float(np.max(np.abs(x))), "max abs of")


def _profile_difference(results, claim, of: str = "tau"):
    """Profile difference d of joint j between the claim's serves, on 101 points of s: of ``tau``
    (N m) or of ``q`` as the change from the swing's first sample, theta_j(s) - theta_j(0) (deg;
    every serve starts from the same preparation posture)."""
    (j,) = _joints(claim)
    serves = [s for s in claim["serves"] if s in results["serves"]]
    if len(serves) < 2:
        raise _Missing("at least two serves")
    grid = np.linspace(0.0, 1.0, 101)
    prof = {}
    for s in serves:
        d = _swing(results, s)
        y = d["tau"][:, j - 1] if of == "tau" else np.rad2deg(d["q"][:, j - 1] - d["q"][0, j - 1])
        prof[s] = np.interp(grid, d["s"], y)
    rms = {s: float(np.sqrt(np.mean(p**2))) for s, p in prof.items()}
    diffs = {(a, b): float(np.sqrt(np.mean((prof[a] - prof[b]) ** 2)))
             for i, a in enumerate(serves) for b in serves[i + 1:]}
    big = max(rms.values())
    rel = max(diffs.values()) / big if big > 0 else 0.0
    name, u = (f"tau{j}(t/T)", "N m") if of == "tau" else (f"theta{j}(t/T) - theta{j}(0)", "deg")
    text = (f"largest pairwise RMS difference of {name} / largest RMS: {_num(rel)} (RMS "
            + ", ".join(f"{s} {_num(v)}" for s, v in rms.items()) + f" {u}; differences "
            + ", ".join(f"{a}-{b} {_num(v)}" for (a, b), v in diffs.items()) + f" {u})")
    return rel, text


def angle_profiles_similar(results, claim, pub):
    """"Very similar" / "almost the same" angle trends: profile difference d of theta_j(s) -
    theta_j(0) between the claim's serves <= tol. Value: d (1)."""
    rel, text = _profile_difference(results, claim, of="q")
    return rel, text, rel <= claim["tolerance"]


def angle_increases(results, claim, pub):
    """An angle that increases over the swing for every listed serve: smallest net change
    theta_j(T) - theta_j(0) (deg) among the claim's serves > tol. Value: that change (deg)."""
    (j,) = _joints(claim)
    serves = [s for s in claim["serves"] if s in results["serves"]]
    if not serves:
        raise _Missing("the claim's serves")
    change = {}
    for s in serves:
        q = _swing(results, s)["q"][:, j - 1]
        change[s] = float(np.rad2deg(q[-1] - q[0]))
    m = min(change.values())
    return m, f"theta{j}(T) - theta{j}(0): " + ", ".join(f"{s} {_signed(v)}" for s, v in change.items()) + " deg", \
        m > claim["tolerance"]


def profiles_similar(results, claim, pub):
    """"Very similar" torque profiles: profile difference d of tau_j between the serves <= tol.
    Value: d (1)."""
    rel, text = _profile_difference(results, claim)
    return rel, text, rel <= claim["tolerance"]


def profiles_differ(results, claim, pub):
    """Torque profiles that "differ substantially": profile difference d between the serves >= tol.
    Value: d (1)."""
    rel, text = _profile_difference(results, claim)
    return rel, text, rel >= claim["tolerance"]


def inertial_dominance(results, claim, pub):
    """Inertial terms dominate: smallest mean|tau_in,j| / mean|tau_g,j| on s > published (Sec. 5.3's
    onset, ``claims.inertial_dominance_from`` of ``data/paper.toml``) among the listed joints >= tol.
    Value: that ratio (1)."""
    if pub is None:
        raise DataFileError(f"claims.toml: claim '{claim['id']}' (inertial_dominance) needs published = the "
                            "paper.toml key of the onset t/T (claims.inertial_dominance_from, Sec. 5.3)")
    s0 = float(pub)
    d = _swing(results, claim["serves"][0])
    m = d["s"] > s0
    if not np.any(m):
        raise _Missing(f"samples in s > {s0:g}")
    ratios = {}
    for j in _joints(claim):
        g = float(np.mean(np.abs(d["tau_g"][m, j - 1])))
        i = float(np.mean(np.abs(d["tau_in"][m, j - 1])))
        ratios[j] = i / g if g > 0 else float("inf")
    worst = min(ratios.values())
    return worst, (f"mean abs tau_in / mean abs tau_g on t/T > {s0:g}: "
                   + ", ".join(f"theta{j} {_num(v)}" for j, v in ratios.items())), worst >= claim["tolerance"]


def _elevation_deg(v) -> float:
    """Elevation of a vector above the horizontal plane, deg: atan2(v_z, |(v_x, v_y)|)."""
    v = np.asarray(v, dtype=float).reshape(3)
    return float(np.degrees(np.arctan2(v[2], np.hypot(v[0], v[1]))))


#: Reductions of a per-serve results quantity for :func:`ranked_first` (name -> (function, label)).
MEASURES = {
    "value": (lambda x: float(np.asarray(x, dtype=float)), "value"),
    "mean": (lambda x: float(np.mean(np.asarray(x, dtype=float))), "mean over the swing"),
    "range": (lambda x: float(np.ptp(np.asarray(x, dtype=float))), "range (max - min) over the swing"),
    "fraction_below_zero": (lambda x: float(np.mean(np.asarray(x, dtype=float) < 0.0)),
                            "fraction of the swing (samples uniform in s) below zero"),
    "elevation_deg": (_elevation_deg, "elevation above the horizontal"),
    "z": (lambda x: float(np.asarray(x, dtype=float).reshape(3)[2]), "z component"),
}


def ranked_first(results, claim, pub):
    """The named serve ranks first: with m = ``measure`` of ``serves.<serve>.<quantity>`` per
    serve, ``compare = "ratio"``: m_target / max m_other > tol (unit 1; tol 1 = strictly larger);
    ``compare = "difference"``: m_target - max m_other > tol (in ``quantity_unit``). ``against``:
    the serves compared with (default: the others in the results). Value: that ratio or difference."""
    target = claim["serves"][0]
    against = claim.get("against") or [s for s in _SERVES if s != target and s in results["serves"]]
    fn, label = MEASURES[claim["measure"]]
    q, qu = claim["quantity"], claim["quantity_unit"]
    vals = {}
    for s in [target, *against]:
        x = _get(results, f"serves.{s}.{q}")
        a = np.asarray(x, dtype=float)
        if a.size == 0 or not np.all(np.isfinite(a)):
            raise _Missing(f"serves.{s}.{q}")
        vals[s] = fn(a)
    other = max(vals[s] for s in against)
    best = max(against, key=lambda s: vals[s])
    if claim["compare"] == "ratio":
        value = vals[target] / other if other > 0 else float("inf")
        how = f"{target} / {best} {_num(value)}"
    else:
        value = vals[target] - other
        how = f"{target} - {best} {_signed(value)}{'' if qu in ('1', '-') else ' ' + qu}"
    u = "" if qu in ("1", "-") else f" {qu}"
    text = (f"{label} of {q}: " + ", ".join(f"{s} {_num(v)}" for s, v in vals.items()) + f"{u}; {how}")
    return value, text, value > claim["tolerance"]


PREDICATES = {f.__name__: f for f in (torque_plateau, torque_sign_reversal, torque_small_then_rising, angle_range,
                                      torque_peak_at_least, torque_variation, largest_variation_for,
                                      largest_peak_for, profiles_similar, profiles_differ, inertial_dominance,
                                      ranked_first, angle_profiles_similar, angle_increases)}
#: How each predicate compares its value with the claim's tolerance (for the threshold column).
PREDICATE_OPS = {"torque_plateau": "≤", "torque_sign_reversal": ">", "torque_small_then_rising": "≤",
                 "angle_range": "≤", "torque_peak_at_least": "≥", "torque_variation": "≥",
                 "largest_variation_for": ">", "largest_peak_for": ">", "profiles_similar": "≤",
                 "profiles_differ": "≥", "inertial_dominance": "≥", "ranked_first": ">",
                 "angle_profiles_similar": "≤", "angle_increases": ">"}


# --------------------------------------------------------------------------------------------
# Output
# --------------------------------------------------------------------------------------------
#: The per-serve keys a law's series replaces (:func:`law_results`).
LAW_SERIES_KEYS = ("T", "t", "q", "tau", "tau_in", "tau_g", "tau_peak")


def law_results(results: dict, law: str) -> dict:
    """``results`` with each serve's swing (``T, t, q, tau, tau_in, tau_g, tau_peak``) replaced by
    that serve's ``laws.<law>`` entry (``servelib.laws.compare``): the results a claim sees when the
    swing follows ``law``. Keys outside the swing (ball, impact, Table 1) are kept.
    :class:`InputError` when a serve lacks the law."""
    if not isinstance(results, dict) or not isinstance(results.get("serves"), dict):
        raise InputError("results must be a dict with a 'serves' dict (see paper/README.md, results.json)")
    serves = {}
    for name, r in results["serves"].items():
        L = (r.get("laws") or {}).get(law)
        if L is None:
            raise InputError(f"results serves.{name}.laws has no law {law!r} (laws there: {sorted(r.get('laws') or {})})")
        serves[name] = {**r, **{k: L[k] for k in LAW_SERIES_KEYS if k in L}}
    return {**results, "serves": serves, "law": law}


def evaluate_claims_by_law(results: dict, names=None, claims: list[dict] | None = None) -> dict:
    """``{law: [ClaimRow]}``: :func:`evaluate_claims` on :func:`law_results` for each law of
    ``names`` (default ``results["laws_compared"]``). A row's ``expected`` is the claim's
    ``expected_by_law[law]`` when data/claims.toml gives one, else the status itself (no expectation)."""
    claims = load_claims() if claims is None else claims
    names = list(results.get("laws_compared") or []) if names is None else list(names)
    out = {}
    for law in names:
        rows = evaluate_claims(law_results(results, law), claims)
        out[law] = [dataclasses.replace(r, expected=c.get("expected_by_law", {}).get(law, r.status))
                    for r, c in zip(rows, claims)]
    return out


def surviving(by_law: dict) -> dict:
    """``{law: number of claims reproduced or holding by construction}``."""
    return {law: sum(r.status in ("reproduced", BY_CONSTRUCTION) for r in rows) for law, rows in by_law.items()}


def _cell(x) -> str:
    return str(x).replace("\n", " ").replace("|", "\\|")


def _value_text(v) -> str:
    if isinstance(v, list):
        return "[" + ", ".join(_value_text(x) for x in v) + "]"
    if isinstance(v, float):
        return f"{v:g}"
    return str(v)


def assumption_entries() -> list[tuple[str, object]]:
    """``(file stem, Entry)`` of every ``data/*.toml`` entry with origin assumption or literature."""
    return [(stem, e) for stem, e in all_entries() if e.origin in ("assumption", "literature")]


def law_plausibility(results: dict) -> dict:
    """``{law: True | False | None}``: whether every serve's swing under that law meets the
    plausibility goals (``serves.<serve>.laws.<law>.plausible``, :mod:`servelib.laws.compare`:
    among them, no joint at its speed cap at impact); ``None`` where the results do not say."""
    out = {}
    for law in results.get("laws_compared") or []:
        v = [(r.get("laws") or {}).get(law, {}).get("plausible") for r in results["serves"].values()]
        out[law] = None if any(x is None for x in v) else all(v)
    return out


def law_column(law: str, plausible: bool | None) -> str:
    """The header of a law column: ``under law X (plausibility: met / not met)``."""
    return f"under law {law}" + ("" if plausible is None else f" (plausibility: {'met' if plausible else 'not met'})")


def claims_markdown(rows: list[ClaimRow], mode: str | None = None, by_law: dict | None = None,
                    plausible: dict | None = None) -> str:
    """The text of ``paper/claims.md`` (deterministic: no dates); ``by_law``
    (:func:`evaluate_claims_by_law`) adds a status column per trajectory law, headed with whether
    the law's swings are plausible (``plausible``, :func:`law_plausibility`)."""
    by_law = by_law or {}
    plausible = plausible or {}
    counts = {s: sum(r.status == s for r in rows) for s in STATUSES}
    off = [r for r in rows if not r.as_expected]
    out = ["# Claims ledger", "",
           "Every numeric or testable statement of the paper (`data/claims.toml`), checked against the "
           "regenerated results by `servelib.ledger`."
           + (f" Mode: `{mode}`." if mode else ""), "",
           "Statuses: *reproduced* (the check passes and nothing in the pipeline forces it), *holds by "
           "construction* (it passes because an input or constraint of the pipeline enforces it, named in the "
           "status), *within 1°* (a Table 1 angle off by more than half the printed digit but at most 1 deg), "
           "*differs* (the check fails; the row gives by how much), *not reproducible* (the results lack the "
           "quantity). The threshold column gives the comparison the check makes.", "",
           "Summary: " + ", ".join(f"{n} {s}" for s, n in counts.items()) + f" of {len(rows)} claims; "
           + (f"not at the status data/claims.toml expects: {len(off)} (" + ", ".join(f"`{r.id}`" for r in off) + ")"
              if off else "every status as data/claims.toml expects") + ".", "",
           *(["Law columns: the status of each claim when the swing follows that trajectory law "
              "(`servelib.laws`, each law its own T; the ball, impact and Table 1 claims do not depend on the "
              "swing). Claims kept (reproduced or by construction) per law: "
              + ", ".join(f"{law} {n} of {len(rows)}" for law, n in surviving(by_law).items()) + ". A law "
              "column is a verdict under a plausible swing only where its header says the plausibility goals are "
              "met (servelib.laws.compare: shoulder moment at maximal external rotation, trunk torque, speeds, "
              "sequence, no joint at its speed cap at impact).", ""]
             if by_law else []),
           "| id | where | published | regenerated | threshold | status | "
           + "".join(f"{law_column(law, plausible.get(law))} | " for law in by_law) + "reason |",
           "|---|---|---|---|---|---|" + "---|" * len(by_law) + "---|"]
    for i, r in enumerate(rows):
        st = r.verdict if r.as_expected else f"**{r.verdict}** (expected {r.expected})"
        cols = []
        for law, lr in by_law.items():
            x = lr[i]
            cols.append(x.status if x.as_expected else f"**{x.status}** (expected {x.expected})")
        out.append("| " + " | ".join(_cell(x) for x in (f"`{r.id}`", r.where, r.published, r.regenerated,
                                                          r.tolerance, st, *cols, r.reason)) + " |")
    out += ["", "## Assumptions and literature inputs", "",
            "Every entry of `data/*.toml` whose origin is `assumption` or `literature` (the paper does not "
            "state these).", "", "| file | key | value | unit | origin | source |", "|---|---|---|---|---|---|"]
    for stem, e in assumption_entries():
        out.append("| " + " | ".join(_cell(x) for x in (stem, f"`{e.key}`", _value_text(e.value), e.unit,
                                                          e.origin, e.source)) + " |")
    return "\n".join(out) + "\n"


def write_claims(rows: list[ClaimRow], out_dir, *, mode: str | None = None, by_law: dict | None = None,
                 plausible: dict | None = None) -> Path:
    """Write ``<out_dir>/claims.md`` atomically (temporary file, then rename). Returns its path."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    path = out / "claims.md"
    text = claims_markdown(rows, mode, by_law, plausible)
    atomic_write_text(path, text)
    return path


def mismatches(rows: list[ClaimRow]) -> list[ClaimRow]:
    """Rows whose status is not the one ``data/claims.toml`` expects."""
    return [r for r in rows if not r.as_expected]
