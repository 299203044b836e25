"""Design a serve: a request (speed, spin, aim, contact, player) -> posture, swing and torques
(floor 5, beside :mod:`servelib.artifacts`: it runs the pipeline's stage functions and writes
the artifacts of one serve; ``servelib serve``).

:func:`solve` runs the pipeline's stages for one request, with the physics-mode aerodynamics
(``data/aero.toml`` default model, aimed at the bounce)::

    aero.solve_aim       launch velocity of the request's speed and spin from the contact point
    court.judge_serve    net, long, wide: refused with the margin and the fix
    impact.racket_from_ball   racket-head velocity and face normal (refused when the spin needs
                         more friction than mu or lies mostly about the face normal)
    ik.solve_serves      impact posture of the player's chain within the ranges of motion
    pipeline.plan_serve_swing / pipeline.serve_result   the trajectory law and inverse dynamics,
                         the same stage functions as ``pipeline.run``

:func:`design` also writes ``results.json`` (the per-serve schema of ``servelib reproduce``, plus
``request`` and ``player``), the kinogram, angle and torque figures and ``serve.rrd`` through
:class:`servelib.io.Publisher` (one transaction; an impossible request writes nothing).

Frames (:mod:`servelib.body`): every computed number is in the paper's frame, ``x`` toward the
server's dominant side; a request's court points (aim, contact) are in the fixed court frame, ``x``
to the right of a server facing the net (``y`` toward the net from the server's baseline, ``z``
up). For a right-hander the two agree; for a left-hander the court is mirrored ``x -> -x`` into
the paper's frame, so a left-hander's deuce serve is computed as a right-hander's ad serve; the
kinogram and the recording mirror it back into the court frame (:func:`mirror_state`).
Spins are given in the paper's frame (topspin about ``-x``, sidespin about ``+z`` curving the ball
away from the dominant side), so "a kick" means the same spin for either hand.
"""

from __future__ import annotations

import copy
import dataclasses
import math
import re
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from servelib import aero, body, ik, impact, laws, pipeline, trajectory
from servelib.court import CourtParams, describe_clearance, judge_serve
from servelib.errors import InputError, ServelibError, SolverError, check_range
from servelib.kinematics import chain_names, default_chain, to_body
from servelib.params import load, read_toml

#: Chain models a request may name at import time (:func:`allowed_chains` reads ``data/chains/``).
CHAINS = chain_names()
#: Trajectory laws a request may name (:data:`servelib.laws.ALL_LAWS`: Sec. 4's cubic, the plausible
#: swings and the predictive law).
LAWS = tuple(laws.ALL_LAWS)
#: Named targets (:func:`named_target`: inside the service box, ``data/serve.toml`` [targets]) and
#: the paper's corresponding points (``data/paper.toml`` [targets], the paper's serves only).
TARGETS = {"wide": "wide", "body": "body", "T": "t_zone"}
COURTS = ("deuce", "ad")
RPM = 2.0 * math.pi / 60.0  # rad/s per rpm (a unit conversion)
KMH = 1.0 / 3.6  # m/s per km/h
#: Keys of a request (TOML tables and their keys).
SCHEMA = {
    "ball": ("speed", "spin_rpm", "spin_axis", "topspin_rpm", "sidespin_rpm"),
    "aim": ("target", "court", "point"),
    "contact": ("point", "offset"),
    "stance": ("offset",),
    "player": ("height", "mass", "sex", "hand"),
    "model": ("chain", "law", "T"),
    "label": ("name", "kind"),
    "posture": tuple(dict.fromkeys(n for c in CHAINS for n in ik.posture_inputs(c))),
}


def allowed_chains() -> tuple:
    """The chains a request may name (``model.chain``): the files of ``data/chains/``."""
    return chain_names()


def allowed_laws() -> tuple:
    """The trajectory laws :func:`solve` accepts (:data:`servelib.laws.ALL_LAWS`)."""
    return LAWS


def speed_max() -> float:
    """The fastest ball speed a request may ask for, m/s (``data/serve.toml`` limits.speed_max)."""
    return load("serve").number("limits.speed_max", "m/s", 1.0, aero.AeroParams.from_data().speed_max)


def _speed_range() -> str:
    v = speed_max()
    return f"(0, {v:g}] m/s = (0, {v / KMH:.0f}] km/h"


def speed_echo(value) -> str | None:
    """The request's speed as it was given beside its SI value when given in km/h:
    ``"150 km/h (41.67 m/s)"``; ``None`` for a speed given in m/s (the SI number says it all)."""
    v = _speed(value)
    if isinstance(value, str):
        m = re.fullmatch(r"\s*([-+0-9.eE]+)\s*(m/s|km/h|kmh|kph)?\s*", value)
        if m.group(2) in ("km/h", "kmh", "kph"):
            return f"{float(m.group(1)):g} km/h ({v:.2f} m/s)"
    return None


def _speed(value) -> float:
    """A speed in m/s from a number (m/s) or a string ``"<number> m/s"`` / ``"<number> km/h"``."""
    if isinstance(value, str):
        m = re.fullmatch(r"\s*([-+0-9.eE]+)\s*(m/s|km/h|kmh|kph)?\s*", value)
        v = None
        if m:
            try:
                v = float(m.group(1))
            except ValueError:
                v = None
        if v is None or not math.isfinite(v):
            raise InputError(f"ball speed {value!r} must be a number in m/s or '<number> m/s' / "
                             f"'<number> km/h' in the allowed range {_speed_range()}")
        return v * (KMH if m.group(2) in ("km/h", "kmh", "kph") else 1.0)
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise InputError(f"ball speed must be a number (m/s) or a string with km/h in the allowed range "
                         f"{_speed_range()}, got {value!r}")
    return float(value)


def _bounded(name: str, value, lo: float, hi: float, unit: str, *, lo_open: bool = False,
             above_ok: bool = False) -> float:
    """``value`` as a float in ``[lo, hi]`` (``(lo, hi]`` with ``lo_open``), else an
    :class:`InputError` naming ``name``, the allowed range and, for a number outside it, the nearest
    allowed value (``lo`` itself excluded when open: then no nearest is named). ``above_ok``: a
    finite value above ``hi`` is returned (a later stage refuses it with a fix of its own)."""
    rng = f"{'(' if lo_open else '['}{lo}, {hi}] {unit}".rstrip()
    try:
        v = float(value) if not isinstance(value, (str, bytes, bool)) else math.nan
    except (TypeError, ValueError):
        v = math.nan
    if not math.isfinite(v):
        what = "a number" if isinstance(value, (str, bytes, bool)) or not isinstance(value, (int, float)) else \
            "a finite number"
        raise InputError(f"{name} must be {what} in the allowed range {rng}, got {value!r}")
    if above_ok and v > hi:
        return v
    try:
        return check_range(name, v, lo, hi, unit, lo_open=lo_open)
    except InputError as exc:
        if v > hi:
            raise InputError(f"{exc}; the nearest allowed is {name} = {hi:g} {unit}".rstrip()) from None
        if not lo_open:
            raise InputError(f"{exc}; the nearest allowed is {name} = {lo:g} {unit}".rstrip()) from None
        raise


def _posture(posture, chain: str) -> dict:
    """A request's stated impact angles (``{name: deg}``) checked against ``chain``'s posture inputs
    (:func:`servelib.ik.posture_inputs`): each a known name and inside its joint's range of motion,
    else :class:`InputError` naming ``posture.<name>``, the range and the nearest allowed value."""
    inputs = ik.posture_inputs(chain)
    if not isinstance(posture, dict):
        raise InputError(f"posture must be a table of angles (deg) named {', '.join(inputs) or 'nothing on ' + chain}")
    if posture and not inputs:
        raise InputError(f"posture.{next(iter(posture))}: chain {chain!r} states no posture inputs at impact "
                         f"(chains that do: {', '.join(c for c in allowed_chains() if ik.posture_inputs(c))})")
    out = {}
    for name, v in posture.items():
        if name not in inputs:
            raise InputError(f"posture.{name} is not a posture input of chain {chain!r}; allowed: {', '.join(inputs)}")
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            e = inputs[name]
            raise InputError(f"posture.{name} must be a number (deg) in [{e.lower_deg:g}, {e.upper_deg:g}], got {v!r}")
        out[name] = ik.posture_value(inputs[name], v)
    return out


def _vector(name: str, value, n: int) -> np.ndarray:
    try:
        a = np.asarray(value, dtype=float)
    except (TypeError, ValueError) as exc:
        raise InputError(f"{name} must be {n} numbers, got {value!r}") from exc
    if a.shape != (n,) or not np.all(np.isfinite(a)):
        raise InputError(f"{name} must be {n} finite numbers, got {value!r}")
    return a


@dataclass(frozen=True)
class ServeRequest:
    """What a serve must do and who serves it.

    Attributes
    ----------
    speed : float
        Ball launch speed, m/s (``(0, speed_max]`` of ``data/aero.toml``).
    spin : ndarray (3,)
        Ball spin at launch, rad/s, paper frame (``x`` toward the dominant side): from ``spin_rpm``
        about ``spin_axis``, or ``topspin_rpm`` (about ``-x``) and ``sidespin_rpm`` (about ``+z``).
    aim : ndarray (2,)
        Court point the ball must bounce on, m, fixed court frame (``x`` to the server's right).
    target, court : str
        The named target (``wide``/``body``/``T`` or ``"point"``) and the court (``deuce``/``ad``)
        the server stands on.
    contact : ndarray (3,) or None
        Contact point, m, fixed court frame; ``None``: ``contact_offset`` from the stance, or from
        stature (:func:`servelib.body.contact_point`).
    contact_offset : ndarray (3,) or None
        Contact point relative to where the server stands (the body frame's origin, the ground point
        below the hip), m: ``x`` toward the server's dominant side, ``y`` toward the net, ``z`` up.
    stance : float or None
        Where the server stands: the distance from the centre mark along the baseline, m, on the
        ``court``'s half (``[0, singles half width]``, ``data/court.toml``); ``None``: the chain's
        ``frames.server_position`` (3.0 m, ``data/kinematics.toml``).
    player : servelib.body.Player
    chain, law : str
        Chain model (:data:`CHAINS`) and trajectory law (:func:`allowed_laws`).
    T : float or None
        Swing duration, s (``data/serve.toml`` ``request.T``); ``None``: the law's own choice.
    name, kind : str
        A label for the artifacts; ``kind`` (``flat``/``slice``/``kick``) the figure style,
        by default from the spin (``data/serve.toml`` ``request.flat_spin_max``).
    speed_given : str or None
        The speed as the request gave it when not in m/s (:func:`speed_echo`,
        ``"150 km/h (41.67 m/s)"``), echoed in ``results.json`` and the summary line.
    posture : dict or None
        Stated impact angles replacing the chain's (``{name: deg}``, names of
        :func:`servelib.ik.posture_inputs`, each inside its joint's range of motion); ``None``: the
        chain's own (``data/chains/<chain>.toml`` ``[ik.inputs]``).
    """

    speed: float
    spin: np.ndarray
    aim: np.ndarray
    court: str = "deuce"
    target: str = "point"
    contact: np.ndarray | None = None
    contact_offset: np.ndarray | None = None
    stance: float | None = None
    player: body.Player = field(default_factory=body.Player.subject)
    chain: str = field(default_factory=default_chain)
    law: str = "paper"
    T: float | None = None
    name: str = "serve"
    kind: str = ""
    speed_given: str | None = None
    posture: dict | None = None

    def __post_init__(self):
        a = aero.AeroParams.from_data()
        object.__setattr__(self, "speed", _bounded("ball speed", self.speed, 0.0, speed_max(), "m/s", lo_open=True,
                                                   above_ok=True))
        w = _vector("ball spin", self.spin, 3)
        if np.linalg.norm(w) > a.spin_max:
            raise InputError(f"ball spin {np.linalg.norm(w) / RPM:.0f} rpm is above the largest accepted "
                             f"{a.spin_max / RPM:.0f} rpm ({a.spin_max:g} rad/s, data/aero.toml limits.spin_max; "
                             f"allowed range [0, {a.spin_max / RPM:.0f}] rpm, the largest measured about "
                             f"{load('serve').number('limits.spin_record', 'rpm', 0.0, 1e5):.0f} rpm)")
        object.__setattr__(self, "spin", w)
        object.__setattr__(self, "aim", _vector("aim point", self.aim, 2))
        if self.court not in COURTS:
            raise InputError(f"aim court must be one of {COURTS}, got {self.court!r}")
        if self.contact is not None:
            object.__setattr__(self, "contact", _vector("contact point", self.contact, 3))
        if self.contact_offset is not None:
            if self.contact is not None:
                raise InputError("give contact.point (court frame) or contact.offset (from the stance), not both")
            object.__setattr__(self, "contact_offset", _vector("contact offset", self.contact_offset, 3))
        if self.stance is not None:
            half = CourtParams.from_data().singles_half_width
            object.__setattr__(self, "stance", _bounded("stance offset", self.stance, 0.0, half, "m"))
        if not isinstance(self.player, body.Player):
            raise InputError(f"player must be a servelib.body.Player, got {type(self.player).__name__}")
        if not isinstance(self.chain, str) or self.chain not in allowed_chains():
            raise InputError(f"model chain must be one of {allowed_chains()}, got {self.chain!r}")
        if self.law not in allowed_laws():
            raise InputError(f"model law must be one of {allowed_laws()}, got {self.law!r}")
        if self.posture is not None:
            object.__setattr__(self, "posture", _posture(self.posture, self.chain))
        if self.T is not None:
            lo, hi = load("serve").array("request.T", "s", (2,), 0.0, 10.0)
            object.__setattr__(self, "T", _bounded("model T", self.T, lo, hi, "s"))
        if not self.kind:
            object.__setattr__(self, "kind", spin_kind(self.spin))
        if self.kind not in aero.SERVES:
            raise InputError(f"label kind must be one of {aero.SERVES}, got {self.kind!r}")
        if self.speed_given is not None and not isinstance(self.speed_given, str):
            raise InputError(f"speed_given must be a string or None, got {self.speed_given!r}")
        if not re.fullmatch(r"[A-Za-z0-9_.-]{1,64}", str(self.name)):
            raise InputError(f"label name must be 1-64 letters, digits, '_', '.', '-', got {self.name!r}")

    # -- construction ------------------------------------------------------------------------------
    @classmethod
    def from_dict(cls, d: dict, where: str = "request") -> "ServeRequest":
        """From the TOML-shaped dict of :data:`SCHEMA` (tables ``ball``, ``aim``, ``contact``,
        ``player``, ``model``, ``label``); unknown tables or keys raise :class:`InputError`."""
        if not isinstance(d, dict):
            raise InputError(f"{where} must be a table of {sorted(SCHEMA)}")
        for t, v in d.items():
            if t not in SCHEMA:
                raise InputError(f"{where}: unknown table [{t}]; allowed: {', '.join(SCHEMA)}")
            if not isinstance(v, dict):
                raise InputError(f"{where}: [{t}] must be a table with keys {SCHEMA[t]}")
            bad = [k for k in v if k not in SCHEMA[t]]
            if bad:
                raise InputError(f"{where}: unknown key {t}.{bad[0]}; allowed in [{t}]: {', '.join(SCHEMA[t])}")
        ball, aim, con = d.get("ball", {}), d.get("aim", {}), d.get("contact", {})
        pl, mod, lab = d.get("player", {}), d.get("model", {}), d.get("label", {})
        if "speed" not in ball:
            raise InputError(f"{where}: ball.speed is required (m/s, or a string with km/h)")
        spin = _spin_from(ball)
        court = aim.get("court", "deuce")
        if "point" in aim and "target" in aim:
            raise InputError(f"{where}: give aim.target or aim.point, not both")
        if "point" in aim:
            target, point = "point", _vector("aim point", aim["point"], 2)
        else:
            target = aim.get("target", "T")
            if target not in TARGETS:
                raise InputError(f"aim target must be one of {tuple(TARGETS)} or an aim point [x, y] (m), got {target!r}")
            if court not in COURTS:
                raise InputError(f"aim court must be one of {COURTS}, got {court!r}")
            point = named_target(target, court)
        subject, bd = body.Player.subject(), load("body")
        h, m = bd.array("player.height", "m", (2,), 0.5, 3.0), bd.array("player.mass", "kg", (2,), 10.0, 300.0)
        player = body.Player(height=_bounded("player height", pl.get("height", subject.height), *h, "m"),
                             mass=_bounded("player mass", pl.get("mass", subject.mass), *m, "kg"),
                             sex=pl.get("sex", "male"), hand=pl.get("hand", "right"))
        return cls(speed=_speed(ball["speed"]), speed_given=speed_echo(ball["speed"]), spin=spin, aim=point,
                   court=court, target=target,
                   contact=con.get("point"), contact_offset=con.get("offset"),
                   stance=d.get("stance", {}).get("offset"), player=player, chain=mod.get("chain", default_chain()),
                   law=mod.get("law", "paper"), T=mod.get("T"), name=lab.get("name", "serve"),
                   kind=lab.get("kind", ""), posture=d.get("posture") or None)

    @classmethod
    def from_toml(cls, path) -> "ServeRequest":
        """Read a request file (tables of :data:`SCHEMA`; README.md "Design a serve")."""
        try:
            d, _ = read_toml(path, "request file")
        except ServelibError as exc:
            raise InputError(str(exc)) from exc
        return cls.from_dict(d, where=Path(path).name)

    @classmethod
    def from_args(cls, args) -> "ServeRequest":
        """From ``servelib serve`` flags (an ``argparse.Namespace``); a request file given as the
        positional argument is read first and the flags override its keys."""
        path = request_path(args)
        return cls.from_dict(request_tables(args), where=Path(path).name if path else "request")

    # -- output ------------------------------------------------------------------------------------
    def speed_text(self) -> str:
        """The speed as requested beside SI (``"150 km/h (41.67 m/s)"``), or ``"<v> m/s"``."""
        return self.speed_given if self.speed_given else f"{self.speed:g} m/s"

    def as_dict(self) -> dict:
        """The request as resolved (SI units, paper-frame spin, fixed-court-frame points)."""
        return {"speed": float(self.speed), "speed_requested": self.speed_text(), "spin": self.spin.tolist(),
                "spin_rpm": float(np.linalg.norm(self.spin) / RPM), "aim_point": self.aim.tolist(),
                "target": self.target, "court": self.court,
                "contact": None if self.contact is None else self.contact.tolist(),
                "contact_offset": None if self.contact_offset is None else self.contact_offset.tolist(),
                "stance": self.stance,
                "player": self.player.as_dict(), "chain": self.chain, "law": self.law,
                "T": self.T, "name": self.name, "kind": self.kind, "posture": self.posture}


def request_path(args):
    """The one request file of ``servelib serve`` flags (``args.request``: a path, or a list of at
    most one, as the command parses it), or ``None``."""
    path = getattr(args, "request", None)
    if isinstance(path, (list, tuple)):
        if len(path) > 1:
            raise InputError(f"one request file expected here, got {len(path)} (servelib.squad designs several)")
        path = path[0] if path else None
    return path or None


def request_tables(args) -> dict:
    """The request tables (:data:`SCHEMA`) of ``servelib serve`` flags (an ``argparse.Namespace``):
    the request file ``args.request`` when given, read first, with the flags overriding its keys."""
    d: dict = {}
    path = request_path(args)
    if path:
        try:
            d, _ = read_toml(path, "request file")
        except ServelibError as exc:
            raise InputError(str(exc)) from exc
        d = {k: dict(v) if isinstance(v, dict) else v for k, v in d.items()}
    flags = {("ball", "speed"): "speed", ("ball", "spin_rpm"): "spin_rpm", ("ball", "spin_axis"): "spin_axis",
             ("ball", "topspin_rpm"): "topspin", ("ball", "sidespin_rpm"): "sidespin",
             ("aim", "target"): "target", ("aim", "court"): "court", ("aim", "point"): "aim",
             ("contact", "point"): "contact", ("contact", "offset"): "contact_offset",
             ("stance", "offset"): "stance", ("player", "height"): "height", ("player", "mass"): "mass",
             ("player", "sex"): "sex", ("player", "hand"): "hand", ("model", "chain"): "chain",
             ("model", "law"): "law", ("model", "T"): "T", ("label", "name"): "name",
             ("label", "kind"): "kind"}
    for (t, k), a in flags.items():
        v = getattr(args, a, None)
        if v is None:
            continue
        tab = d.setdefault(t, {})
        if not isinstance(tab, dict):
            raise InputError(f"request: [{t}] must be a table")
        if (t, k) == ("aim", "point"):
            tab.pop("target", None)
        if (t, k) == ("contact", "point"):
            tab.pop("offset", None)
        if (t, k) == ("contact", "offset"):
            tab.pop("point", None)
        if (t, k) == ("aim", "target"):
            tab.pop("point", None)
        if k in ("spin_rpm", "spin_axis"):
            tab.pop("topspin_rpm", None)
            tab.pop("sidespin_rpm", None)
        if k in ("topspin_rpm", "sidespin_rpm"):
            tab.pop("spin_rpm", None)
            tab.pop("spin_axis", None)
        tab[k] = v
    for item in getattr(args, "posture", None) or []:
        name, eq, value = str(item).partition("=")
        try:
            deg = float(value)
        except ValueError:
            deg = None
        if not eq or not name.strip() or deg is None:
            raise InputError(f"--posture {item!r} must be NAME=DEG, e.g. --posture wrist_flexion=10")
        tab = d.setdefault("posture", {})
        if not isinstance(tab, dict):
            raise InputError("request: [posture] must be a table")
        tab[name.strip()] = deg
    return d


def _spin_from(ball: dict) -> np.ndarray:
    has_total = "spin_rpm" in ball or "spin_axis" in ball
    has_parts = "topspin_rpm" in ball or "sidespin_rpm" in ball
    if has_total and has_parts:
        raise InputError("ball spin: give spin_rpm with spin_axis, or topspin_rpm/sidespin_rpm, not both")
    if has_total:
        if "spin_rpm" not in ball or "spin_axis" not in ball:
            raise InputError("ball spin: spin_rpm needs spin_axis (3 numbers, paper frame: x toward the "
                             "dominant side, y toward the net, z up) and the other way round")
        rpm = check_range("ball spin_rpm", ball["spin_rpm"], 0.0, None, "rpm")
        axis = _vector("ball spin_axis", ball["spin_axis"], 3)
        n = float(np.linalg.norm(axis))
        if not n > 0:
            raise InputError("ball spin_axis must be a nonzero direction, got [0, 0, 0]")
        return rpm * RPM * axis / n
    top = check_range("ball topspin_rpm", ball.get("topspin_rpm", 0.0), None, None, "rpm")
    side = check_range("ball sidespin_rpm", ball.get("sidespin_rpm", 0.0), None, None, "rpm")
    return np.array([-top * RPM, 0.0, side * RPM])


def spin_kind(spin) -> str:
    """``flat`` below ``request.flat_spin_max`` (``data/serve.toml``), else ``kick`` when the
    topspin (about ``-x``) exceeds the sidespin (about ``+z``), else ``slice`` (a label)."""
    w = np.asarray(spin, dtype=float)
    if np.linalg.norm(w) / RPM < load("serve").number("request.flat_spin_max", "rpm", 0.0, 1e5):
        return "flat"
    return "kick" if -w[0] >= abs(w[2]) else "slice"


def named_target(target: str, court: str) -> np.ndarray:
    """Court point ``(x, y)`` (m, fixed court frame) of a named target on ``court``, derived from the
    service box's lines (``data/court.toml``) and ``data/serve.toml`` [targets]: ``margin`` short of
    the service line; across the box, ``margin`` inside the singles sideline (``wide``), ``margin``
    off the centre service line (``T``) or ``body_fraction`` of the half width from it (``body``).
    On the deuce court the box lies at ``x < 0`` (diagonally across from a server at ``x > 0``),
    mirrored ``x -> -x`` for the ad court."""
    if target not in TARGETS:
        raise InputError(f"aim target must be one of {tuple(TARGETS)}, got {target!r}")
    if court not in COURTS:
        raise InputError(f"aim court must be one of {COURTS}, got {court!r}")
    c, t = CourtParams.from_data(), load("serve")
    h = c.singles_half_width
    m = t.number("targets.margin", "m", 0.0, 0.25 * (c.service_line_y - c.net_y))
    f = t.number("targets.body_fraction", "1", 0.0, 1.0)
    x = {"wide": h - m, "body": f * h, "T": m}[target]
    return np.array([-x if court == "deuce" else x, c.service_line_y - m])


# --------------------------------------------------------------------------------------------------
# Frames
# --------------------------------------------------------------------------------------------------
def hand_sign(player: body.Player) -> float:
    """+1 for a right-hander (paper frame = fixed court frame), -1 for a left-hander (x mirrored)."""
    return 1.0 if player.hand == "right" else -1.0


def frame_side(court: str, player: body.Player) -> str:
    """The court the server stands on, read in the paper's frame: a left-hander's deuce is ``ad``."""
    if player.hand == "right":
        return court
    return "ad" if court == "deuce" else "deuce"


def to_paper_frame(p, player: body.Player) -> np.ndarray:
    """Fixed-court-frame point(s) (..., 2 or 3) -> the paper's frame (``x`` toward the dominant side)."""
    p = np.array(p, dtype=float)
    p[..., 0] *= hand_sign(player)
    return p


def _fmt_point(p) -> str:
    return "(" + ", ".join(f"{v:.2f}" for v in p) + ")"


# --------------------------------------------------------------------------------------------------
# The stages
# --------------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Design:
    """A solved request: the :class:`servelib.pipeline.ServeResult` (paper frame), the request and
    the stage timings (s)."""

    request: ServeRequest
    result: pipeline.ServeResult
    side: str
    timings: dict
    #: The request's values beyond the recorded human range (:func:`request_warnings`).
    warnings: tuple = ()
    #: Computed once per design: its literature comparison and plausibility (pure functions of it).
    cache: dict = field(default_factory=dict, compare=False, repr=False, init=False)

    @property
    def what(self) -> str:
        return describe(self.request)


def describe(req: ServeRequest) -> str:
    """``"kick at 40 m/s to (-0.10, 23.29)"``: the request in one phrase, for messages."""
    return f"{req.kind} at {req.speed_text()} to {_fmt_point(req.aim)}"


def chain_for(req: ServeRequest):
    """The player's chain (paper frame) standing on the request's court (at ``req.stance`` from
    the centre mark when given), and its side there."""
    side = frame_side(req.court, req.player)
    model = body.player_model(req.player, chain=None if req.chain == default_chain() else req.chain)
    pos = np.array(model.server_position_C, dtype=float)
    if req.stance is not None:
        pos[0] = req.stance
    pos[0] = abs(pos[0]) if side == "deuce" else -abs(pos[0])  # the deuce half is x > 0 in the paper frame
    if not np.array_equal(pos, model.server_position_C):
        model = dataclasses.replace(model, server_position_C=_ro(pos))
    return model, side


def contact_of(req: ServeRequest, model) -> np.ndarray:
    """The contact point (m, paper frame) of ``req`` for the chain ``model`` standing where
    :func:`chain_for` puts it: the request's court point, its offset from the stance, or the
    stature's (:func:`servelib.body.contact_point`)."""
    if req.contact is not None:
        return to_paper_frame(req.contact, req.player)
    if req.contact_offset is not None:
        return np.asarray(model.server_position_C, dtype=float) + req.contact_offset
    return body.contact_point(req.player, model)


def _ro(a):
    a = np.array(a, dtype=float)
    a.setflags(write=False)
    return a


def check_aim_in_box(req: ServeRequest, side: str, court: CourtParams) -> None:
    """Refuse an aim outside the service box (the bounce lands on the aim)."""
    p = to_paper_frame(req.aim, req.player)
    (x0, x1), (y0, y1) = court.service_box(side)
    m, what, s = court.line_margin, describe(req), hand_sign(req.player)
    if p[1] > y1 + m:
        raise InputError(f"{what}: lands {p[1] - y1:.2f} m beyond the service line; aim at y <= "
                         f"{y1 + m:.3f} m or lower the speed")
    if p[1] < y0 - m:
        raise InputError(f"{what}: lands {y0 - p[1]:.2f} m short of the net; aim at y >= {y0:.3f} m "
                         f"(between the net and the service line at {y1:.3f} m)")
    wide, wrong = (x0 - p[0], p[0] - x1) if side == "deuce" else (p[0] - x1, x0 - p[0])
    edge = x0 if side == "deuce" else x1
    if wide > m:
        raise InputError(f"{what}: lands {wide:.2f} m wide of the singles sideline; aim at |x| <= "
                         f"{abs(edge) + m:.3f} m on the {req.court} box's half")
    if wrong > m:
        lim = ("x <= 0" if s * (1 if side == "deuce" else -1) > 0 else "x >= 0")
        raise InputError(f"{what}: lands {wrong:.2f} m across the centre service line, in the wrong box; "
                         f"a {req.court}-court serve goes to the diagonal box, aim at {lim} m")


#: Bisection steps of :func:`speed_limit` (halves a bracket of up to 100 m/s to about 0.02 m/s).
SPEED_BISECTIONS = 13


def _clears(r0, speed, spin, aim, a, ball, court, side):
    """``True``/``False``: the launch of ``speed`` to ``aim`` clears the net; ``None``: out of range."""
    try:
        sol = aero.solve_aim(r0, speed, spin, aim, a.default_model, at=a.physics_aim_at, ball=ball, aero=a)
    except SolverError:
        return None
    fl = aero.fly(r0, sol.launch_velocity, spin, a.default_model, ball=ball, court=court, aero=a)
    return "net" not in judge_serve(fl, court, side).faults


def speed_limit(r0, speed, spin, aim, side: str, kind: str) -> float | None:
    """The speed bound that would fix a refused launch (m/s, 0.01 m/s below/above the true bound),
    by bisection on full aim solves and reference flights: ``kind="net"``, the highest speed up to
    ``speed`` whose launch to ``aim`` clears the net; ``kind="range"``, the lowest speed above
    ``speed`` (up to ``speed_max``) that reaches ``aim``. ``None`` when no speed in the bracket works."""
    a, ball, court = aero.AeroParams.from_data(), aero.BallParams.from_data(), CourtParams.from_data()
    if kind == "net":
        lo, hi = None, speed  # find the largest v with clears(v) True
        v = speed
        for _ in range(SPEED_BISECTIONS):  # a lower bracket end that clears
            v *= 0.7
            c = _clears(r0, v, spin, aim, a, ball, court, side)
            if c is None:
                return None
            if c:
                lo = v
                break
        if lo is None:
            return None
        for _ in range(SPEED_BISECTIONS):
            mid = 0.5 * (lo + hi)
            c = _clears(r0, mid, spin, aim, a, ball, court, side)
            lo, hi = (mid, hi) if c else (lo, mid)
        return math.floor(lo * 100.0) / 100.0
    lo, hi = speed, a.speed_max  # find the smallest v that reaches the aim
    if _clears(r0, hi, spin, aim, a, ball, court, side) is None:
        return None
    for _ in range(SPEED_BISECTIONS):
        mid = 0.5 * (lo + hi)
        lo, hi = (lo, mid) if _clears(r0, mid, spin, aim, a, ball, court, side) is not None else (mid, hi)
    return math.ceil(hi * 100.0) / 100.0


def check_speed_limit(req: ServeRequest, r0, aim, side: str) -> None:
    """Refuse a ball speed above :func:`speed_max` with the fastest speed that designs this serve:
    the limit itself when its launch to ``aim`` clears the net, else the highest speed below it
    that does (:func:`speed_limit`, bisection on the aim solver and the reference flight)."""
    top = speed_max()
    if req.speed <= top:
        return
    a, ball, court = aero.AeroParams.from_data(), aero.BallParams.from_data(), CourtParams.from_data()
    fix = (math.floor(top * 100.0) / 100.0 if _clears(r0, top, req.spin, aim, a, ball, court, side)
           else speed_limit(r0, top, req.spin, aim, side, "net"))
    how = ("" if fix is None else f"; lower the speed to {fix:.2f} m/s ({fix / KMH:.1f} km/h)"
           + ("" if fix == math.floor(top * 100.0) / 100.0 else ", the fastest that clears the net to this aim"))
    raise InputError(f"{describe(req)}: ball speed {req.speed:.2f} m/s ({req.speed / KMH:.1f} km/h) is above the "
                     f"fastest a request may ask, {top:g} m/s (data/serve.toml limits.speed_max; the fastest serve "
                     f"on record is {load('serve').number('limits.speed_record_men', 'm/s'):g} m/s); allowed range "
                     f"{_speed_range()}{how}")


def request_warnings(req: ServeRequest) -> list:
    """The request's values beyond the recorded human range (``data/serve.toml`` [limits]): designed,
    with one sentence each (ball speed above the fastest serve on record of the player's sex, spin
    above the largest measured, stature above the tallest professional, body mass outside the
    professionals', a requested ``T`` outside the paper's 0.25-0.35 s of professional serves)."""
    lim, out = load("serve"), []
    sex = "men" if req.player.sex == "male" else "women"
    rec = lim.number(f"limits.speed_record_{sex}", "m/s", 1.0, 200.0)
    if req.speed > rec:
        out.append(f"ball speed {req.speed:.2f} m/s ({req.speed / KMH:.1f} km/h) is above the fastest {sex}'s serve on "
                   f"record, {rec:g} m/s ({rec / KMH:.0f} km/h): no measured serve to set the design beside")
    rpm, spin_rec = float(np.linalg.norm(req.spin) / RPM), lim.number("limits.spin_record", "rpm", 0.0, 1e5)
    if rpm > spin_rec:
        out.append(f"ball spin {rpm:.0f} rpm is above the largest measured serve spin, about {spin_rec:.0f} rpm")
    tall = lim.number("limits.stature_record", "m", 1.0, 3.0)
    if req.player.height > tall:
        out.append(f"player height {req.player.height:.2f} m is above the tallest professional players' {tall:.2f} m")
    m_lo, m_hi = lim.array("limits.mass_recorded", "kg", (2,), 10.0, 300.0)
    if not m_lo <= req.player.mass <= m_hi:
        out.append(f"player mass {req.player.mass:.0f} kg is outside the professionals' {m_lo:.0f}-{m_hi:.0f} kg")
    if req.T is not None:
        w = load("laws")
        t0, t1 = w.number("window.T_min", "s", 0.0, 10.0), w.number("window.T_max", "s", 0.0, 10.0)
        if not t0 <= req.T <= t1:
            out.append(f"model T {req.T:.3f} s is outside the {t0:g}-{t1:g} s reported for professional serves")
    return out


def solve_ball(req: ServeRequest, model, side: str) -> aero.ServeLaunch:
    """Ball stage: the launch of the request's speed and spin from the contact point to the aim
    (physics-mode aerodynamics, aimed at the bounce), judged against the box and the net."""
    a = aero.AeroParams.from_data()
    court = CourtParams.from_data()
    check_aim_in_box(req, side, court)
    r0 = contact_of(req, model)
    ball = aero.BallParams.from_data()
    if (req.contact is not None or req.contact_offset is not None) and not r0[2] > ball.radius:
        raise InputError(f"contact point z = {r0[2]:g} m must be above the ball radius {ball.radius:g} m "
                         "(the ball is struck in the air)")
    aim = np.array([*to_paper_frame(req.aim, req.player), 0.0])
    what = describe(req)
    if aim[1] <= r0[1]:
        raise InputError(f"{what}: the aim must lie toward the net from the contact point "
                         f"(aim y {aim[1]:.2f} m <= contact y {r0[1]:.2f} m)")
    check_speed_limit(req, r0, aim, side)
    try:
        sol = aero.solve_aim(r0, req.speed, req.spin, aim, a.default_model, at=a.physics_aim_at, ball=ball, aero=a)
    except SolverError as exc:
        m = re.search(r"lands ([0-9.]+) m from it", str(exc))
        miss = f"the best launch lands {m.group(1)} m from it" if m else "no launch lands on it"
        need = speed_limit(r0, req.speed, req.spin, aim, side, "range")
        fix = f"raise the speed to >= {need:.2f} m/s" if need is not None else "raise the speed"
        raise SolverError(f"{what}: out of range at this speed from the contact {_fmt_point(r0)} m "
                          f"({miss}); {fix} or aim shorter") from exc
    fl = aero.fly(r0, sol.launch_velocity, req.spin, a.default_model, ball=ball, court=court, aero=a)
    j = judge_serve(fl, court, side)
    if not j.legal:
        if "net" in j.faults:
            top = speed_limit(r0, req.speed, req.spin, aim, side, "net")
            fix = f"lower the speed to <= {top:.2f} m/s" if top is not None else "lower the speed"
            raise InputError(f"{what}: hits the net (the ball passes {j.distances['net'] * 1e3:.0f} mm below "
                             f"the cord from a contact {r0[2]:.2f} m high); {fix}, aim deeper or "
                             "raise the contact point")
        parts = ", ".join(f"{f} by {d:.3f} m" for f, d in j.distances.items())
        raise InputError(f"{what}: {parts} ({j.message}); aim inside the box")
    b = to_paper_frame(j.bounce_point[:2], req.player)  # the mirror is its own inverse
    j = dataclasses.replace(j, message=(f"good serve: bounces at ({b[0]:.3f}, {b[1]:.3f}) m (fixed court frame) "
                                        f"in the {req.court} box, {describe_clearance(j.net_clearance)}"))
    return aero.ServeLaunch(
        serve=req.kind, mode="physics", model=a.default_model, at=sol.at, impact_point=np.asarray(r0),
        launch_velocity=sol.launch_velocity, spin=np.array(req.spin), speed=float(req.speed),
        aim=aim, flight=fl, judgement=j, aim_solution=sol,
        provenance=(f"design: {a.default_model} launch of {req.speed:g} m/s and the requested spin from the "
                    f"contact {np.round(r0, 3).tolist()} m (paper frame, x toward the dominant side), solved "
                    f"to {sol.at} on {np.round(aim[:2], 3).tolist()} m"))


#: Bisection steps of :func:`spin_fix` (the spin's scale on (0, 1], to about 1e-4).
SPIN_BISECTIONS = 13


def _spin_words(w) -> str:
    """``"topspin 2500, sidespin 1200 rpm"`` (paper frame: topspin about -x, sidespin about +z), or
    the spin vector in rpm when it has a component along y."""
    w = np.asarray(w, dtype=float) / RPM
    if abs(w[1]) < 0.5:
        return f"topspin {-w[0]:.0f}, sidespin {w[2]:.0f} rpm"
    return "spin_rpm " + ", ".join(f"{v:.0f}" for v in w) + " about x, y, z"


def _spin_designs(req: ServeRequest, launch: aero.ServeLaunch, w) -> bool:
    """Whether the spin ``w`` (rad/s) from the request's contact to its aim is a legal serve the
    impact can give: the aim solved, the net cleared, rolling feasible and within the face-normal limit."""
    a, ball, court = aero.AeroParams.from_data(), aero.BallParams.from_data(), CourtParams.from_data()
    try:
        sol = aero.solve_aim(launch.impact_point, req.speed, w, launch.aim, a.default_model, at=a.physics_aim_at,
                             ball=ball, aero=a)
        fl = aero.fly(launch.impact_point, sol.launch_velocity, w, a.default_model, ball=ball, court=court, aero=a)
        side = frame_side(req.court, req.player)
        if not judge_serve(fl, court, side).legal:
            return False
        rk = impact.racket_from_ball(sol.launch_velocity, w, impact.ImpactParams.from_data())
    except ServelibError:
        return False
    lim = load("serve").number("request.unproducible_spin_fraction", "1", 0.0, 1.0)
    return bool(rk.rolling_feasible) and float(rk.unproducible_fraction) <= lim


def spin_fix(req: ServeRequest, launch: aero.ServeLaunch):
    """The largest spin on the request's axis (rad/s, each component rounded toward zero to whole rpm)
    that designs (:func:`_spin_designs`), by bisection on its scale; ``None`` when none does."""
    w0 = np.asarray(req.spin, dtype=float)
    lo, hi = 0.0, 1.0
    if not _spin_designs(req, launch, 0.0 * w0):
        return None
    for _ in range(SPIN_BISECTIONS):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if _spin_designs(req, launch, mid * w0) else (lo, mid)
    for _ in range(SPIN_BISECTIONS):   # the printed whole-rpm spin must design too
        w = np.trunc(lo * w0 / RPM) * RPM
        if _spin_designs(req, launch, w):
            return w
        lo *= 0.99
    return None


def check_spin(req: ServeRequest, launch: aero.ServeLaunch) -> impact.RacketAtImpact:
    """Impact stage: refuse a spin the rolling impact model cannot produce (friction above ``mu``,
    or more than ``request.unproducible_spin_fraction`` of it about the face normal)."""
    p = impact.ImpactParams.from_data()
    try:
        rk = impact.racket_from_ball(launch.launch_velocity, launch.spin, p)
    except InputError as exc:
        raise InputError(f"{describe(req)}: {exc}") from exc
    rpm = float(np.linalg.norm(req.spin) / RPM)
    if not bool(rk.rolling_feasible):
        need = float(rk.friction_needed)
        fix = spin_fix(req, launch)
        how = ("lower the spin" if fix is None else
               f"lower the spin to {float(np.linalg.norm(fix)) / RPM:.0f} rpm on the same axis "
               f"({_spin_words(fix)})")
        raise InputError(f"{describe(req)}: a {rpm:.0f} rpm spin needs ball-string friction {need:.2f} > mu "
                         f"{p.mu:g} (data/impact.toml friction.mu); {how} or raise the speed")
    lim = load("serve").number("request.unproducible_spin_fraction", "1", 0.0, 1.0)
    frac = float(rk.unproducible_fraction)
    if frac > lim:
        raise InputError(f"{describe(req)}: {100 * frac:.0f}% of the {rpm:.0f} rpm spin is about the racket-face "
                         f"normal, which an impact cannot give (limit {100 * lim:.0f}%); turn the spin axis "
                         "across the flight (topspin about -x, sidespin about +z)")
    return rk


def check_reach(req: ServeRequest, model, r_B, params: ik.IKParams) -> None:
    """Refuse a contact beyond the chain's reach from the hip at its highest (or lowest) height."""
    reach = ik.max_reach(model)
    d_h = float(np.linalg.norm(np.asarray(r_B[:2]) - np.asarray(model.r_hip_B[:2])))
    p = req.player
    if d_h >= reach:
        raise InputError(f"contact point {_fmt_point(req.contact if req.contact is not None else r_B)} m: "
                         f"{d_h - reach:.2f} m beyond the {reach:.2f} m reach of a {p.height:.2f} m player's "
                         "chain horizontally; move it over the hitting shoulder")
    up = math.sqrt(reach * reach - d_h * d_h)
    hi, lo = params.hip_upper + up, params.hip_lower - up
    if r_B[2] > hi:
        raise InputError(f"contact height {r_B[2]:.2f} m is {r_B[2] - hi:.2f} m beyond the reach of a "
                         f"{p.height:.2f} m player (at most {hi:.2f} m with the hip at its highest "
                         f"{params.hip_upper:.2f} m); lower the contact or give a taller player")
    if r_B[2] < lo:
        raise InputError(f"contact height {r_B[2]:.2f} m is below the lowest reach {lo:.2f} m; raise it")


def ik_params_for(player: body.Player, model=None, posture: dict | None = None) -> ik.IKParams:
    """``data/ik.toml`` with the hip-height bounds scaled by stature (they are the stated subject's).
    For a ``model`` whose chain holds its own inputs: :meth:`servelib.ik.IKParams.for_model` (its hip
    bounds are relative to the model's standing hip height, already the player's; its stated impact
    posture held, with the request's ``posture`` angles in place of the chain's)."""
    if model is not None and ik.chain_inputs(model) == "chain":
        return ik.IKParams.for_model(model, posture=posture)
    p = ik.IKParams.from_data()
    k = body.length_factors(player)["hip_height"]
    if k == 1.0:
        return p
    return dataclasses.replace(p, hip_lower=p.hip_lower * k, hip_upper=p.hip_upper * k)


def solve_posture(req: ServeRequest, model, launch: aero.ServeLaunch, params: ik.IKParams) -> ik.ServePosture:
    """Impact posture within the ranges of motion (``ik.solve_serves``), or a refusal naming the
    contact and the best residual."""
    check_reach(req, model, to_body(model, launch.impact_point), params)
    try:
        return ik.solve_serves(model, {launch.serve: launch}, params)[launch.serve]
    except SolverError as exc:
        m = re.search(r"position \|r_head - r_target\| = ([0-9.e+-]+) m", str(exc))
        n = re.search(r"normal 1 - n_rkt.n_target = ([0-9.e+-]+)", str(exc))
        miss = []
        if m:
            miss.append(f"the head misses the contact by {float(m.group(1)) * 1e3:.0f} mm")
        if n:
            ang = math.degrees(math.acos(max(-1.0, min(1.0, 1.0 - float(n.group(1))))))
            miss.append(f"the face normal misses by {ang:.1f} deg")
        c = req.contact if req.contact is not None else launch.impact_point
        stated = ik.posture_inputs(model.name)
        held = "" if not stated else (" with " + ", ".join(f"{k} {v:g}" for k, v in _stated_posture(req, stated).items())
                                      + " deg held")
        raise SolverError(f"{describe(req)} from the contact {_fmt_point(c)} m: no posture within the "
                          f"ranges of motion{held} reaches it ({'; '.join(miss) or 'IK failed'}); "
                          "move the contact over the hitting shoulder, or change the aim or spin") from exc


def _stated_posture(req: ServeRequest, stated: dict) -> dict:
    """The impact angles the IK holds for ``req`` (deg): the request's posture over the chain's."""
    return {k: (req.posture or {}).get(k, e.value_deg) for k, e in stated.items()}


#: Bisection steps of :func:`contact_fix` (the way from the stature's contact, to 1/256 of it: a few
#: millimetres, below the centimetre the fix is printed at; each failing step is a failed IK solve).
CONTACT_BISECTIONS = 8


def _contact_designs(req: ServeRequest) -> bool:
    """Whether ``req`` passes the ball, impact and impact-posture stages of :func:`solve`."""
    try:
        model, side = chain_for(req)
        launch = solve_ball(req, model, side)
        check_spin(req, launch)
        solve_posture(req, model, launch, ik_params_for(req.player, model, req.posture))
    except ServelibError:
        return False
    return True


def _with_contact(req: ServeRequest, r0_paper, model) -> ServeRequest:
    """``req`` with its contact moved to ``r0_paper`` (m, paper frame), given as the request gave it
    (a court point or an offset from the stance), rounded to the centimetre."""
    if req.contact_offset is not None:
        off = np.round(np.asarray(r0_paper) - model.server_position_C, 2)
        return dataclasses.replace(req, contact_offset=off)
    return dataclasses.replace(req, contact=np.round(to_paper_frame(r0_paper, req.player), 2))


def contact_fix(req: ServeRequest) -> str | None:
    """A verified way out of a contact the chain cannot reach (:func:`_contact_designs`): the stance
    that puts the hitting shoulder over a court-frame contact (when inside the singles half), else the
    contact nearest the request on the straight way to the stature's contact
    (:func:`servelib.body.contact_point`), by bisection; ``None`` when neither designs."""
    model, side = chain_for(req)
    r = contact_of(req, model)
    half = CourtParams.from_data().singles_half_width
    if req.contact is not None:
        x = r[0] - model.lengths["clavicle"]   # the body origin below the hitting shoulder, paper frame
        stance = round(abs(x), 2)
        if (x > 0) == (side == "deuce") and stance <= half:
            if _contact_designs(dataclasses.replace(req, stance=stance)):
                return f"or stand at stance offset {stance:.2f} m from the centre mark (the hitting shoulder under it)"
    c0 = body.contact_point(req.player, model)
    if not _contact_designs(_with_contact(req, c0, model)):
        return None
    lo, hi = 0.0, 1.0
    for _ in range(CONTACT_BISECTIONS):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if _contact_designs(_with_contact(req, c0 + mid * (r - c0), model)) else (lo, mid)
    for _ in range(CONTACT_BISECTIONS):   # the printed, rounded contact must design too
        fixed = _with_contact(req, c0 + lo * (r - c0), model)
        if _contact_designs(fixed):
            break
        lo *= 0.9
    else:
        return None
    which = ("contact offset", fixed.contact_offset) if req.contact_offset is not None else ("contact", fixed.contact)
    return (f"the {which[0]} {_fmt_point(which[1])} m designs (the closest to the request on the straight way to "
            "the stature's contact)")


#: Bisection steps of :func:`posture_fix` (the way from a posture that designs to the stated one, to
#: 1/256 of it: below the 0.1 deg the fix is printed at for a way of up to 25 deg; each failing step
#: is a failed IK solve).
POSTURE_BISECTIONS = 8


def _with_posture(req: ServeRequest, base: dict, want: dict, s: float) -> ServeRequest:
    """``req`` stating the posture the fraction ``s`` of the way from ``base`` to ``want`` (deg, the
    same names), rounded to 0.1 deg."""
    return dataclasses.replace(req, posture={k: round(base[k] + s * (want[k] - base[k]), 1) for k in want})


def _free_posture(req: ServeRequest, stated: dict) -> dict | None:
    """The IK's impact posture for ``req`` with the joints of ``stated`` (:func:`servelib.ik.posture_inputs`)
    set free, its cost keeping them near the stated values by the file's ``ik.weights``: ``{name: deg}``
    rounded to 0.1 deg inside each range; ``None`` when even that IK fails."""
    try:
        model, side = chain_for(req)
        launch = solve_ball(req, model, side)
        check_spin(req, launch)
        p = ik_params_for(req.player, model, req.posture)
        held = {e.joint for e in stated.values()}
        P = solve_posture(req, model, launch, dataclasses.replace(p, fixed=tuple(j for j in p.fixed if j not in held)))
    except ServelibError:
        return None
    return {k: float(np.clip(round(float(np.rad2deg(P.ik.q[e.joint - 1])), 1), e.lower_deg, e.upper_deg))
            for k, e in stated.items()}


def _posture_that_designs(req: ServeRequest, stated: dict) -> dict | None:
    """A posture (``{name: deg}`` over every input of ``stated``) with which ``req`` passes the
    impact-posture stage (:func:`_contact_designs`): the chain's own when the request states
    another, else :func:`_free_posture`; ``None`` when neither."""
    if req.posture and _contact_designs(dataclasses.replace(req, posture=None)):
        return {k: e.value_deg for k, e in stated.items()}
    post = _free_posture(req, stated)
    return post if post is not None and _contact_designs(dataclasses.replace(req, posture=post)) else None


def _posture_text(moved: dict) -> str:
    return (", ".join(f"posture.{k} = {v:g} deg" for k, v in moved.items()) + " designs ("
            + " ".join(f"--posture {k}={v:g}" for k, v in moved.items()))


def _swing_solves(req: ServeRequest) -> bool:
    """Whether ``req`` passes every stage of :func:`solve` up to and including its swing."""
    try:
        model, side = chain_for(req)
        launch = solve_ball(req, model, side)
        check_spin(req, launch)
        P = solve_posture(req, model, launch, ik_params_for(req.player, model, req.posture))
        tp = trajectory.TrajectoryParams.for_model(P.model, sex=req.player.sex)
        pipeline.plan_serve_swing(P, tp, req.T, law=req.law, body=body.player_body(req.player, P.model),
                                  cross_check=False)
    except ServelibError:
        return False
    return True


def swing_posture_fix(req: ServeRequest) -> str | None:
    """A verified way out of a swing the requested law cannot give at the stated impact posture
    (when :func:`swing_fix` finds none): the IK's posture with the stated joints free
    (:func:`_free_posture`), stated instead, with which the whole design up to the swing solves
    (:func:`_swing_solves`); ``None`` on a chain without posture inputs or when that fails too."""
    stated = ik.posture_inputs(req.chain)
    if not stated:
        return None
    want, post = _stated_posture(req, stated), _free_posture(req, stated)
    if post is None or post == want or not _swing_solves(dataclasses.replace(req, posture=post)):
        return None
    return (_posture_text({k: v for k, v in post.items() if v != want[k]})
            + f"; the IK's impact posture with the stated angles free, with which the {req.law} law solves the swing)")


def posture_fix(req: ServeRequest) -> str | None:
    """A verified way out of a stated impact posture (the chain's, or the request's ``posture``)
    with which no impact posture reaches the contact (:func:`_contact_designs`): the posture nearest
    the stated one on the straight way to one that designs (:func:`_posture_that_designs`), by
    bisection, each step verified; ``None`` on a chain without posture inputs or when none designs."""
    stated = ik.posture_inputs(req.chain)
    if not stated:
        return None
    want = _stated_posture(req, stated)
    base = _posture_that_designs(req, stated)
    if base is None:
        return None
    lo, hi = 0.0, 1.0
    for _ in range(POSTURE_BISECTIONS):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if _contact_designs(_with_posture(req, base, want, mid)) else (lo, mid)
    for _ in range(POSTURE_BISECTIONS):   # the printed, rounded posture must design too
        fixed = _with_posture(req, base, want, lo)
        if _contact_designs(fixed):
            break
        lo *= 0.9
    else:
        return None
    how = ("the closest to the stated posture on the straight way to one that reaches the contact; the stated one "
           f"is data/chains/{req.chain}.toml [ik.inputs] and the request's [posture])")
    if not _swing_solves(fixed):   # the swing must solve there too, else the way's far end, if it does
        fixed, how = dataclasses.replace(req, posture=base), "a posture with which the contact is reached and the swing solves)"
        if not _swing_solves(fixed):
            return None
    return _posture_text({k: v for k, v in fixed.posture.items() if v != want[k]}) + "; " + how


def solve(req: ServeRequest, *, progress=None, cross_check: bool = False) -> Design:
    """Run the stages for ``req`` (module docstring); raises :class:`InputError` /
    :class:`SolverError` with one line naming the input, the margin and the fix. ``cross_check``:
    also solve the cubic's QP with cvxpy/OSQP and require the closed form's agreement
    (:func:`servelib.trajectory.plan_swing`; ``solver_agreement`` in results.json, else null);
    off by default, as it costs more than the rest of the stages on the paper's chain."""
    timings: dict = {}
    cfg = pipeline.PipelineConfig.from_data()
    with pipeline._stage("ball flight and aim (Sec. 3)", timings, progress):
        model, side = chain_for(req)
        launch = solve_ball(req, model, side)
    with pipeline._stage("impact model and IK (Sec. 2)", timings, progress):
        check_spin(req, launch)
        try:
            P = solve_posture(req, model, launch, ik_params_for(req.player, model, req.posture))
        except ServelibError as exc:
            fix = contact_fix(req) if req.contact is not None or req.contact_offset is not None else None
            if fix is None:
                fix = posture_fix(req)
            if fix is None:
                raise
            raise type(exc)(f"{exc}; {fix}") from exc
    player_body = body.player_body(req.player, P.model)
    with pipeline._stage("trajectory (Sec. 4)", timings, progress):
        tp = trajectory.TrajectoryParams.for_model(P.model, sex=req.player.sex)
        try:
            swing = pipeline.plan_serve_swing(P, tp, req.T, law=req.law, body=player_body, cross_check=cross_check)
        except ServelibError as exc:
            # a law that does not solve may solve at another T or by the other law; speed caps that admit
            # no impact velocity (InputError) depend on the impact posture only
            fix = swing_fix(req, P, tp, player_body) if isinstance(exc, SolverError) else None
            if fix is None:
                fix = swing_posture_fix(req)
            if fix is None:
                raise
            raise type(exc)(f"{exc}; {fix}") from exc
    with pipeline._stage("inverse dynamics (Sec. 5)", timings, progress):
        res = pipeline.serve_result(launch, P, swing, player_body, cfg)
    return Design(request=req, result=res, side=side, timings=timings, warnings=tuple(request_warnings(req)))


#: Durations tried by :func:`swing_fix`: the nearest this many of the law's window grid.
SWING_FIX_DURATIONS = 2


def swing_fix(req: ServeRequest, P, tp, player_body) -> str | None:
    """A verified way out of a swing the requested law does not solve: a duration ``T`` of the
    law's window (``data/laws.toml`` [T], :func:`servelib.laws.common.T_grid`) for which the same
    law solves, tried from the nearest to the failed one (the requested ``T``, or the law's own
    choice, which for both laws is the effort law's; the window's middle when even that fails), at
    most :data:`SWING_FIX_DURATIONS` of them, else
    the other optimising law (effort for torque and torque for effort) at the requested ``T``; each
    tried by solving it. ``None`` when none solves or the law has no alternatives (the closed forms)."""
    from servelib.laws.common import LawSettings, T_grid

    others = {"torque": "effort", "effort": "torque"}
    if req.law not in others:
        return None

    def solves(law, T):
        try:
            pipeline.plan_serve_swing(P, tp, T, law=law, body=player_body, cross_check=False)
        except ServelibError:
            return False
        return True

    grid = T_grid(LawSettings.from_data(P.model))
    failed = req.T
    if failed is None:   # the law's own choice of T: the torque law takes the effort law's, the effort law its own
        try:
            failed = pipeline.plan_serve_swing(P, tp, None, law="effort", body=player_body, cross_check=False).T
        except ServelibError:
            failed = float(np.median(grid))
    order = [t for t in grid[np.argsort(np.abs(grid - failed), kind="stable")] if not np.isclose(t, failed)]
    for T in order[:SWING_FIX_DURATIONS]:
        if solves(req.law, float(T)):
            return f"the {req.law} law solves it with T = {T:.3g} s (model.T, --T {T:.3g})"
    if solves(others[req.law], req.T):
        return f"the {others[req.law]} law solves it (model.law = \"{others[req.law]}\", --law {others[req.law]})"
    return None


def swing_outside_rom(r: pipeline.ServeResult) -> dict:
    """How far the swing leaves the ranges of motion of the chain's inputs (deg): ``{"theta<j>":
    largest excess}`` for the joints that leave them by more than the laws' limit tolerance
    (``servelib.laws.common.LIMIT_ATOL``, rad). The IK keeps the impact posture inside and
    the preparation posture lies inside; the cubic law of Sec. 4 constrains only its ends, so the
    path between may leave them (reported, not refused)."""
    from servelib.laws.common import LIMIT_ATOL

    p = ik.IKParams.for_model(r.model)
    over = np.maximum(np.max(r.q - p.upper, axis=0), np.max(p.lower - r.q, axis=0))
    return {f"theta{j + 1}": float(np.rad2deg(over[j])) for j in np.flatnonzero(over > LIMIT_ATOL)}


#: The measured quantities a design is set beside (``data/literature.toml``): the anatomical
#: moments Elliott et al. 2003 give at maximal external rotation, and the speeds of
#: ``TrajectoryParams.physiology`` (Fleisig et al. 2003, peaks before impact).
LITERATURE_MOMENTS = ("shoulder_internal_rotation", "elbow_varus")


def _lit_row(lit, key: str, unit: str, quantity: str, model: float, model_time: float | None, model_frame: str) -> dict:
    e = lit.entries[key]
    ref = lit.number(key, unit)
    return {"quantity": quantity, "event": lit.descriptor(key, "event"), "group": lit.descriptor(key, "group"),
            "frame": lit.descriptor(key, "frame"), "sign": lit.descriptor(key, "sign"), "model_frame": model_frame,
            "model": None if model is None else float(model),
            "model_time_before_impact_s": None if model_time is None else float(model_time),
            "literature": ref, "unit": unit, "ratio": None if model is None else float(model) / ref, "source": e.source}


def literature_rows(r: pipeline.ServeResult, sex: str, bw_height: float) -> list:
    """The swing ``r`` beside the measured serves, like with like (``data/literature.toml``: each
    value's event, group, frame and sign): one row per quantity, ``{"quantity", "event", "group",
    "frame", "sign", "model_frame", "model", "model_time_before_impact_s", "literature", "unit",
    "ratio", "source"}``, the references of ``sex``'s group where the source gives one, else pooled.

    * ``MER`` (Elliott et al. 2003's shoulder internal-rotation and elbow varus moments, Fleisig et
      al. 2003's external-rotation angle): the model's value at its own maximal external rotation,
      the sample of the largest trunk-referenced external rotation
      (:func:`servelib.anatomy.mer_sample`, ``data/laws.toml`` [events]);
    * ``peak of one sign`` (the horizontal-adduction moment, % of ``bw_height`` = body weight x
      stature, N m): the largest value of that sign over the swing;
    * ``peak before impact`` (Fleisig et al. 2003's speeds): the largest rate of the motion's sense
      (``TrajectoryParams.physiology_sign``; a magnitude where it is 0) over the swing, which ends at
      impact;
    * ``impact`` (Reid, Elliott & Alderson 2007's racket speed, men only): the racket-head speed at
      the last sample (the swing ends at impact).
    """
    from servelib import anatomy

    lit, ev = load("literature"), load("laws")
    group = trajectory.SEX_GROUP[sex]
    T = float(r.t[-1])
    before = lambda k: T - float(r.t[k])  # noqa: E731
    m = anatomy.anatomical_moments(r.model, r.body, r.q, r.qd, r.qdd, None if r.hip is None else r.hip.a_root(r.t, T))
    if anatomy.has_elbow(r.model):
        er, _ = anatomy.trunk_external_rotation(r.model, r.q, r.chain,
                                                np.deg2rad(ev.number("events.er_branch_low", "deg", -360.0, 360.0)))
        k = anatomy.mer_sample(r.model, r.q, np.deg2rad(ev.number("events.mer_min_elbow_flexion", "deg", 0.0, 90.0)),
                               r.chain, np.deg2rad(ev.number("events.er_branch_low", "deg", -360.0, 360.0)))
        rows = [_lit_row(lit, "fleisig2003.posture.max_external_rotation", "deg", "shoulder external rotation at MER",
                         np.rad2deg(er[k]), before(k), "trunk-referenced (servelib.anatomy.trunk_external_rotation)")]
    else:  # one rigid shoulder-to-wrist arm: no forearm about the humerus, no MER (servelib.anatomy.has_elbow)
        k, none = None, "not compared: the chain has no elbow, so no maximal external rotation"
        rows = [_lit_row(lit, "fleisig2003.posture.max_external_rotation", "deg", "shoulder external rotation at MER",
                         None, None, none)]
        rows += [_lit_row(lit, f"elliott2003.{group}.{name}_moment", "N m", f"{name.replace('_', ' ')} moment at MER",
                          None, None, none) for name in LITERATURE_MOMENTS]
    g = load("body").array("gravity.g", "m/s^2", (3,))
    spine = r.chain.R_body[-1, list(r.model.bodies).index("torso"), :, 2]
    held = (" (an input: the IK holds the trunk at its stated angles, the chain's [ik.inputs])"
            if {1, 2, 3} <= {e.joint for e in ik.posture_inputs(r.model.name).values()} else "")
    rows.append(_lit_row(lit, "fleisig2003.posture.trunk_tilt_at_impact", "deg", "trunk tilt above horizontal at impact",
                         np.rad2deg(np.arcsin(np.clip(-spine @ g / np.linalg.norm(g), -1.0, 1.0))), 0.0,
                         "elevation of the torso's long axis (hip to sternal notch) above the horizontal" + held))
    for name in LITERATURE_MOMENTS:
        v = getattr(m, name)
        if v is not None and k is not None:
            rows.append(_lit_row(lit, f"elliott2003.{group}.{name}_moment", "N m",
                                 f"{name.replace('_', ' ')} moment at MER", v[k], before(k), "anatomical axes"))
    had = 100.0 * m.shoulder_horizontal_adduction / bw_height
    j = int(np.argmax(had))
    rows.append(_lit_row(lit, f"elliott2003.{group}.shoulder_horizontal_adduction_moment", "% BW height",
                         "shoulder horizontal adduction moment, peak", had[j], before(j), "thorax superior axis"))
    tp = trajectory.TrajectoryParams.for_model(r.model, sex=sex)
    for name, (_, joints) in (tp.physiology or {}).items():
        sg = (tp.physiology_sign or {}).get(name, 0)
        rate = np.rad2deg(r.qd[:, np.asarray(joints) - 1])
        rate = np.abs(rate) if sg == 0 else sg * rate
        i = int(np.unravel_index(np.argmax(rate), rate.shape)[0])
        g = (tp.physiology_group or {})[name]
        rows.append(_lit_row(lit, f"fleisig2003.peak_speed.{g}.{name}", "deg/s", f"{name.replace('_', ' ')} speed, peak",
                             rate.max(), before(i), f"joint rate of theta{', theta'.join(map(str, joints))}"
                             + (" (magnitude)" if sg == 0 else "")))
    if group == lit.descriptor("reid2007.racket_speed", "group"):
        rows.append(_lit_row(lit, "reid2007.racket_speed", "m/s", "racket-head speed at impact",
                             np.linalg.norm(r.v_head[-1]), 0.0, "racket-head centre, world frame"))
    return rows


def literature_comparison(d: Design) -> list:
    """:func:`literature_rows` of the design for its player (sex, body weight x stature); computed
    once per design (a copy returned)."""
    if "literature" not in d.cache:
        g = float(np.linalg.norm(load("body").array("gravity.g", "m/s^2", (3,))))
        pl = d.request.player
        d.cache["literature"] = literature_rows(d.result, pl.sex, g * pl.mass * pl.height)
    return copy.deepcopy(d.cache["literature"])


#: The literature row judged against the internal-rotation band (``data/laws.toml``
#: plausibility.ir_low..ir_high x the group's mean); the other moment rows are judged against its
#: upper end only (a light load is not implausible, a load above every measured serve is).
IR_ROW = "shoulder internal rotation moment at MER"
GROUP_WORD = {"men": "men's", "women": "women's", "pooled": "pooled"}


@dataclass(frozen=True)
class PlausibilityLimits:
    """The bounds a plausible design stays within: ``data/laws.toml`` [plausibility]
    (``ir_band`` (lo, hi) and ``speed_factor``, x the literature mean, 1; ``trunk_max`` N m;
    ``at_cap_fraction`` 1) and ``data/serve.toml`` plausibility.rom_tolerance (deg)."""

    ir_band: tuple
    trunk_max: float
    speed_factor: float
    at_cap_fraction: float
    rom_tolerance: float

    @classmethod
    def from_data(cls) -> "PlausibilityLimits":
        from servelib.laws.compare import plausibility_bounds   # the laws' goals read the same bounds

        return cls(**plausibility_bounds(),
                   rom_tolerance=load("serve").number("plausibility.rom_tolerance", "deg", 0.0, 90.0))


def _check(check: str, quantity: str, value: float, unit: str, passed: bool, limit: str, reason: str) -> dict:
    return {"check": check, "quantity": quantity, "value": float(value), "unit": unit, "limit": limit,
            "passed": bool(passed), "reason": None if passed else reason}


def cap_checks(d: Design, lim: PlausibilityLimits) -> tuple:
    """One check per capped joint: |dq_j/dt| at impact below ``at_cap_fraction`` of its speed cap
    (the player's sex's caps, :class:`servelib.laws.LawSettings`); returns ``(checks, caps rad/s)``."""
    r = d.result
    tp = trajectory.TrajectoryParams.for_model(r.model, sex=d.request.player.sex)
    caps = laws.LawSettings.from_data(r.model, traj=tp).speed_cap
    out = []
    for j in np.flatnonzero(np.isfinite(caps)):
        v, c = float(np.rad2deg(abs(r.qd[-1, j]))), float(np.rad2deg(caps[j]))
        out.append(_check("speed cap at impact", f"theta{j + 1}", v, "deg/s", v < lim.at_cap_fraction * c,
                          f"< {100 * lim.at_cap_fraction:.0f} % of the cap {c:.0f} deg/s",
                          f"{_joint(r.model, f'theta{j + 1}')} at {100 * v / c:.0f} % of its speed cap at impact "
                          f"({v:.0f} of {c:.0f} deg/s)"))
    return out, caps


def rom_checks(r: pipeline.ServeResult, lim: PlausibilityLimits) -> list:
    """One check per joint whose swing leaves its range of motion (:func:`swing_outside_rom`): failed
    beyond ``rom_tolerance`` deg."""
    return [_check("range of motion", k, v, "deg", v <= lim.rom_tolerance, f"<= {lim.rom_tolerance:g} deg outside",
                   f"the swing leaves the range of motion of {_joint(r.model, k)} by {v:.0f} deg "
                   f"(tolerance {lim.rom_tolerance:g} deg)") for k, v in swing_outside_rom(r).items()]


def _joint(model, key: str) -> str:
    """``"theta2 (torso flexion/extension)"`` on the paper's chain, ``"q10 (forearm
    pronation/supination)"`` on a chain whose joints are ``q`` (its ``[presentation]`` symbol): a
    joint key ``theta<j>`` of results.json in the chain's own words (the label's own ``θ<j>`` prefix
    dropped)."""
    j = int(key[5:])
    label = re.sub(r"^θ\d+\s*", "", model.labels[j - 1])
    return f"{model.presentation.symbol}{j} ({label})"


def trunk_check(r: pipeline.ServeResult, lim: PlausibilityLimits) -> dict:
    """The largest peak |tau| of the trunk joints (the chain's ``trunk`` group) against ``trunk_max``."""
    from servelib.laws.compare import groups_of

    jt = np.asarray(groups_of(r.model)["trunk"]) - 1
    peak = np.max(np.abs(r.torques.tau[:, jt]), axis=0)
    j = int(jt[int(np.argmax(peak))])
    v = float(peak.max())
    return _check("trunk torque", f"theta{j + 1}", v, "N m", v <= lim.trunk_max, f"<= {lim.trunk_max:g} N m",
                  f"trunk peak |tau| {v:.0f} N m at {_joint(r.model, f'theta{j + 1}')} above {lim.trunk_max:g} N m")


def literature_check(row: dict, lim: PlausibilityLimits) -> dict | None:
    """A literature row (:func:`literature_rows`) judged by its ratio to the measured mean: the
    internal-rotation moment at MER inside ``ir_band``, the other moments at most its upper end,
    the speeds at most ``speed_factor``; ``None`` for a row no band applies to (an angle)."""
    q, ratio, unit = row["quantity"], row["ratio"], row["unit"]
    lo, hi = lim.ir_band
    if q == IR_ROW:
        ok, limit = lo <= ratio <= hi, f"{lo:g}-{hi:g} x the mean"
    elif unit in ("N m", "% BW height"):
        ok, limit = ratio <= hi, f"<= {hi:g} x the mean"
    elif unit in ("deg/s", "m/s"):
        ok, limit = ratio <= lim.speed_factor, f"<= {lim.speed_factor:g} x the mean"
    else:
        return None
    return _check("literature", q, row["model"], unit, ok, limit,
                  f"{q} {_num(row['model'])} {unit} is {ratio:.2f} x the {GROUP_WORD[row['group']]} mean "
                  f"{row['literature']:g} {unit} (plausible: {limit})")


def _num(v: float) -> str:
    """``v`` at three significant digits or to the unit, without an exponent."""
    a = abs(v)
    return f"{v:.0f}" if a >= 100 else f"{v:.1f}" if a >= 10 else f"{v:.2f}"


def plausibility(d: Design) -> dict:
    """Whether the design is plausible, with the reasons: ``{"plausible", "reasons",
    "at_speed_cap_at_impact", "checks", "not_evaluable", "not_judged", "caps_deg_s", "cap_fraction",
    "limits", "torque_limits"}``.

    A design is plausible when every check passes (:class:`PlausibilityLimits`):

    * no joint at its speed cap at impact (``at_cap_fraction`` of the cap, :func:`cap_checks`);
    * the swing inside the ranges of motion to ``rom_tolerance`` deg (:func:`rom_checks`);
    * the trunk's peak |tau| at most ``trunk_max`` (:func:`trunk_check`);
    * each literature row of the player's group (:func:`literature_comparison`) inside its band
      (:func:`literature_check`).

    ``reasons`` are the failed checks, one short sentence each; ``not_evaluable`` the literature rows
    the chain cannot show (no model value, e.g. the values at MER on a chain without an elbow);
    ``not_judged`` the rows no band applies to (angles). The chains have no joint-torque limits (the
    torques are results, compared with the literature). Computed once per design (a copy returned)."""
    if "plausibility" not in d.cache:
        d.cache["plausibility"] = _plausibility(d)
    return copy.deepcopy(d.cache["plausibility"])


def _plausibility(d: Design) -> dict:
    r, lim = d.result, PlausibilityLimits.from_data()
    checks, caps = cap_checks(d, lim)
    checks += rom_checks(r, lim)
    checks.append(trunk_check(r, lim))
    not_evaluable, not_judged = [], []
    for row in literature_comparison(d):
        if row["model"] is None:
            not_evaluable.append(f"{row['quantity']} ({row['model_frame']})")
            continue
        c = literature_check(row, lim)
        (not_judged.append(row["quantity"]) if c is None else checks.append(c))
    reasons = [c["reason"] for c in checks if not c["passed"]]
    return {"plausible": not reasons, "reasons": reasons,
            "at_speed_cap_at_impact": [c["quantity"] for c in checks
                                       if c["check"] == "speed cap at impact" and not c["passed"]],
            "checks": checks, "not_evaluable": not_evaluable, "not_judged": not_judged,
            "caps_deg_s": {f"theta{j + 1}": float(np.rad2deg(c)) for j, c in enumerate(caps) if np.isfinite(c)},
            "cap_fraction": lim.at_cap_fraction,
            "limits": {"ir_band": list(lim.ir_band), "trunk_max_N_m": lim.trunk_max, "speed_factor": lim.speed_factor,
                       "rom_tolerance_deg": lim.rom_tolerance},
            "torque_limits": "none (the chain has no joint-torque limits)"}


def verdict(pl: dict) -> str:
    """``"plausible"`` or ``"NOT PLAUSIBLE: <reason>; <reason>"`` of a :func:`plausibility` dict."""
    return "plausible" if pl["plausible"] else "NOT PLAUSIBLE: " + "; ".join(pl["reasons"])


def impact_posture_inputs(r: pipeline.ServeResult, posture: dict | None = None) -> dict:
    """The impact angles that are inputs of the design, not reconstructed: the joints the IK holds
    at a stated value. ``{"theta<j>": {"name", "label", "value_deg", "stated_by", "origin",
    "source", "range_deg"}}`` in joint order: the chain's stated posture
    (:func:`servelib.ik.posture_inputs`: ``name`` its key, ``stated_by`` ``"request"`` for an angle
    of the request's ``posture`` (then ``origin`` ``"request"``), else ``"chain"``) and the other
    joints the IK holds fixed (the grip; ``name`` ``None``). ``value_deg`` is the angle the IK
    returned (the stated one); ``range_deg`` the joint's range of motion."""
    from servelib.kinematics import load_chain

    own = ik.chain_inputs(r.model) == "chain"
    stated = ik.posture_inputs(r.model.name)
    posture = posture or {}
    p = ik.IKParams.for_model(r.model, posture=posture)
    if own:
        fx = load_chain(r.model.name).entries["ik.fixed"]
    else:
        fx = load("ik").entries["fixed.joints"]
    by_joint = {e.joint: e for e in stated.values()}
    out = {}
    for j in sorted(p.fixed):
        e = by_joint.get(j)
        asked = e is not None and e.name in posture
        out[f"theta{j}"] = {"name": None if e is None else e.name, "label": ik.joint_names(r.model)[j - 1],
                            "value_deg": float(np.rad2deg(r.posture.ik.q[j - 1])),
                            "stated_by": "request" if asked else "chain",
                            "origin": "request" if asked else (fx.origin if e is None else e.origin),
                            "source": ("the request's posture." + e.name) if asked else
                            (fx.source if e is None else e.source),
                            "range_deg": [float(np.rad2deg(p.lower[j - 1])), float(np.rad2deg(p.upper[j - 1]))]}
    return out


def impact_posture_outcomes(r: pipeline.ServeResult) -> dict:
    """The impact angles the IK reconstructs (the joints it varies, :attr:`servelib.ik.IKParams.free`)
    and the hip height: ``{"theta<j>": {"label", "value_deg", "range_deg", "at_bound"}, "hip_height_m":
    float}``; ``at_bound``: the angle sits on its range (an active bound of the IK's solution)."""
    p = ik.IKParams.for_model(r.model)
    q = r.posture.ik.q
    out = {}
    for i in p.free:
        lo, hi = float(p.lower[i]), float(p.upper[i])
        out[f"theta{i + 1}"] = {"label": ik.joint_names(r.model)[i], "value_deg": float(np.rad2deg(q[i])),
                                "range_deg": [float(np.rad2deg(lo)), float(np.rad2deg(hi))],
                                "at_bound": bool(min(q[i] - lo, hi - q[i]) <= p.tol_active)}
    out["hip_height_m"] = float(r.posture.ik.hip_height)
    return out


#: The per-serve fields of ``results.json`` that describe the paper's cubic swing (its duration
#: rule, its KKT fit and the fit's sweep over T, the QP cross-check): left out of the entry of a
#: design on another law, whose own swing :func:`swing_record` describes.
CUBIC_FIELDS = ("T_rule", "kkt_residual", "kkt_multipliers", "kkt_residual_sweep", "solver_agreement")


def _json_scalar(v):
    """``v`` as a JSON number, bool or string when it is one (numpy scalars too), else ``None``."""
    if isinstance(v, (bool, np.bool_)):
        return bool(v)
    if isinstance(v, (int, np.integer)):
        return int(v)
    if isinstance(v, (float, np.floating)):
        return float(v) if math.isfinite(v) else None
    if isinstance(v, str):
        return v
    return None


def how_T_was_chosen(d: Design) -> str:
    """How the swing's duration was chosen, in words (``data/trajectory.toml`` for the cubic,
    ``data/laws.toml`` window and torque.T_rule for the other laws)."""
    r, req = d.result, d.request
    if req.T is not None:
        return "requested (model.T)"
    if r.swing_time is not None:
        return f"the cubic's rule {r.swing_time.rule!r} (data/trajectory.toml)"
    if r.law_result.info.get("T_grid") is not None:
        n = len(r.law_result.info["T_grid"]["T"])
        return f"the {req.law} law's least cost on the {n}-point window grid (data/laws.toml [window])"
    return "the effort law's choice, its least cost on the window grid (data/laws.toml torque.T_rule = effort)"


def limit_excess(d: Design) -> dict:
    """How far the swing's samples leave the chain's ranges of motion (rad) and the player's joint
    speed caps (rad/s, :class:`servelib.laws.LawSettings` for the player's sex): the largest excess
    over the samples of the result (0 inside) and the joint where it occurs."""
    r = d.result
    p = ik.IKParams.for_model(r.model)
    rom = np.maximum(np.max(r.q - p.upper, axis=0), np.max(p.lower - r.q, axis=0))
    tp = trajectory.TrajectoryParams.for_model(r.model, sex=d.request.player.sex)
    caps = laws.LawSettings.from_data(r.model, traj=tp).speed_cap
    over = np.where(np.isfinite(caps), np.max(np.abs(r.qd), axis=0) - np.where(np.isfinite(caps), caps, 0.0), -np.inf)
    j, k = int(np.argmax(rom)), int(np.argmax(over))
    return {"range_of_motion_rad": max(0.0, float(rom[j])),
            "range_of_motion_joint": f"theta{j + 1}" if rom[j] > 0 else None,
            "speed_cap_rad_s": max(0.0, float(over[k])) if np.isfinite(over[k]) else 0.0,
            "speed_cap_joint": f"theta{k + 1}" if over[k] > 0 else None}


def swing_record(d: Design) -> dict:
    """``results.json`` ``swing``: the swing the design used. ``{"law", "T", "T_chosen_by", "solver",
    "status", "iterations", "stop", "tolerances", "cost", "cost_name", "residuals", "limit_excess",
    "diagnostics", "T_grid"}``: for the paper's cubic the closed form's KKT residual and its rule; for
    another law (:mod:`servelib.laws`) the law's own solver, status, iteration count, stop reason,
    boundary residuals (``q(0) - theta^I``, ``q(T) - theta^f`` rad, ``J dq/dt(T) - v`` m/s) and the
    scalar entries of its ``info`` (QP iterations, external-rotation rounds and violation, ...)."""
    r, req = d.result, d.request
    excess = limit_excess(d)
    if r.swing is not None:
        sw = r.swing
        return {"law": "paper", "T": float(sw.T), "T_chosen_by": how_T_was_chosen(d), "T_rule": r.swing_time.rule,
                "solver": "closed form KKT (Sec. 4)", "status": "solved", "iterations": 0, "stop": "closed form",
                "tolerances": {}, "cost": None, "cost_name": None,
                "residuals": {"kkt_residual": float(sw.kkt.residual),
                              "impact_velocity_m_s": float(np.linalg.norm(r.v_head[-1] - r.posture.racket.v_racket_W))},
                "limit_excess": excess, "diagnostics": {}, "T_grid": None}
    L = r.law_result
    info = {k: _json_scalar(v) for k, v in L.info.items() if _json_scalar(v) is not None}
    grid = L.info.get("T_grid")
    return {"law": L.law, "T": float(L.T), "T_chosen_by": how_T_was_chosen(d), "solver": L.solver,
            "status": L.status, "iterations": int(L.iterations),
            "stop": str(L.info.get("stop", L.status)),
            "tolerances": {k: _json_scalar(v) for k, v in L.tolerances.items()},
            "cost": float(L.cost), "cost_name": L.cost_name,
            "residuals": {"q_initial_rad": float(np.max(np.abs(L.residual_q0))),
                          "q_final_rad": float(np.max(np.abs(L.residual_qT))),
                          "impact_velocity_m_s": float(np.linalg.norm(L.residual_v))},
            "limit_excess": excess, "diagnostics": info,
            "T_grid": None if grid is None else {"T": pipeline._list(grid["T"]), "cost": pipeline._list(grid["cost"])}}


def results(d: Design, provenance: dict | None = None) -> dict:
    """``results.json`` of a design: ``{"mode": "design", "frame", "request", "player",
    "bounce_point_court", "serves": {name: <reproduce's per-serve entry>}}`` (``paper/README.md``).
    The entry's numbers are in the paper's frame; ``bounce_point_court`` is the bounce in the fixed
    court frame of the request."""
    r, pl = d.result, plausibility(d)
    entry = pipeline.serve_entry(r, {"paper": None, "physics": None,
                                     "physics_mode": pipeline._list(r.launch.launch_velocity)})
    if r.swing is None:
        entry = entry | {"law": r.law}
    out = {"mode": "design", "chain": r.model.name,
           "frame": ("paper frame: x toward the server's dominant side, y toward the net, z up; the "
                     "request's court points are mirrored x -> -x for a left-hander"),
           "request": d.request.as_dict(), "player": {**d.request.player.as_dict(), "side_in_frame": d.side,
                                                      "body": r.body.subject,
                                                      "lengths": {k: float(v) for k, v in r.model.lengths.items()},
                                                      "masses": r.body.masses.tolist()},
           "bounce_point_court": to_paper_frame(r.launch.flight.bounce_point[:2], d.request.player).tolist(),
           "swing_outside_rom_deg": swing_outside_rom(r),
           "literature_comparison": literature_comparison(d),
           "plausibility": pl,
           "verdict": verdict(pl),
           "warnings": list(d.warnings),
           "impact_posture_inputs": impact_posture_inputs(r, d.request.posture),
           "impact_posture_outcomes": impact_posture_outcomes(r),
           "swing": swing_record(d),
           "serves": {d.request.name: entry}}
    if provenance is not None:
        out["provenance"] = provenance
    return out


# --------------------------------------------------------------------------------------------------
# Artifacts
# --------------------------------------------------------------------------------------------------
def mirror_x(a) -> np.ndarray:
    """Points or directions ``(..., 3)`` mirrored ``x -> -x`` (a copy)."""
    a = np.array(a, dtype=float)
    a[..., 0] *= -1.0
    return a


def _mirror_rotations(R) -> np.ndarray:
    """Rotations ``(..., 3, 3)`` conjugated by the mirror ``M = diag(-1, 1, 1)``: ``M R M``, the
    rotation of the mirrored body (a point ``o + R p`` goes to ``M o + (M R M) (M p)``)."""
    R = np.array(R, dtype=float)
    R[..., 0, 1:] *= -1.0
    R[..., 1:, 0] *= -1.0
    return R


def mirror_state(st):
    """A :class:`servelib.kinematics.ChainState` mirrored ``x -> -x``: points, joint axes, racket
    heading and face normal mirrored, body and joint rotations ``M R M``; the angles ``q`` stay the
    paper-frame ones they were computed from. How a left-hander is drawn and recorded in the court
    frame (the computation runs on the mirrored, right-handed chain in the paper's frame)."""
    return dataclasses.replace(st, R_joint=_mirror_rotations(st.R_joint), o_joint=mirror_x(st.o_joint),
                               axis_W=mirror_x(st.axis_W), R_body=_mirror_rotations(st.R_body),
                               o_body=mirror_x(st.o_body), r_head_W=mirror_x(st.r_head_W),
                               v_rkt_W=mirror_x(st.v_rkt_W), n_rkt_W=mirror_x(st.n_rkt_W))


def court_snapshots(sn, player: body.Player):
    """Kinogram snapshots (:class:`servelib.trajectory.Snapshots`, paper frame) in the fixed court
    frame of ``player``: unchanged for a right-hander, mirrored ``x -> -x`` for a left-hander."""
    if hand_sign(player) > 0:
        return sn
    return dataclasses.replace(sn, state=mirror_state(sn.state), v_head=mirror_x(sn.v_head))


def court_recording_data(data, player: body.Player):
    """A design's :class:`servelib.recording.ServeRecordingData` (paper frame) in the fixed court
    frame of ``player``: for a left-hander the chain, the stance, the racket-head velocity and the
    ball's flight and bounce mirrored ``x -> -x`` (angles and torques stay the paper-frame ones)."""
    if hand_sign(player) > 0:
        return data
    opt = lambda a: None if a is None else mirror_x(a)  # noqa: E731
    return dataclasses.replace(
        data, chain=mirror_state(data.chain), racket_velocity=mirror_x(data.racket_velocity),
        ball_r=mirror_x(data.ball_r), ball_v=opt(data.ball_v), bounce_point=opt(data.bounce_point),
        server_position=mirror_x(data.server_position),
        ghost_chain=None if data.ghost_chain is None else mirror_state(data.ghost_chain))


def design_figures(d: Design) -> dict:
    """``{label: Figure}`` of the design (drawn, not saved; the verdict note under each):
    ``Angle7To10``, ``<kind>Serve3D`` (kinogram at ``data/pipeline.toml`` ``snapshot_s`` in the
    fixed court frame: a left-hander is drawn mirrored ``x -> -x``, as seen on court) and
    ``torque7..10`` (on another chain ``jointAngles``, ``<kind>Serve3D``, ``jointTorques``)."""
    from servelib.figures import dynamics as fig_dyn
    from servelib.figures import trajectory as fig_traj

    r, k, pl = d.result, d.request.kind, d.request.player
    cfg = pipeline.PipelineConfig.from_data()
    snaps = {k: court_snapshots(pipeline.result_snapshots(r, cfg.snapshot_s), pl)}
    head = pipeline.result_snapshots(r, np.linspace(0, 1, cfg.head_path_samples)).state.r_head_W
    paths = {k: head if hand_sign(pl) > 0 else mirror_x(head)}
    tp = trajectory.TrajectoryParams.from_data()
    model = None if r.model.presentation.paper else r.model   # the paper's figures
    # no TSweep: the residual-flatness check of Sec. 4.3 is in results.json
    figs = fig_traj.trajectory_figures({k: (r.s, r.q)}, snaps, None, {k: r.T},
                                       (tp.T_min, tp.T_max), paths=paths, model=model)
    figs.update(fig_dyn.torque_figures({k: r.torques}, {k: r.s}, model=model))
    title = figs[fig_traj.LABELS_3D[k]]._suptitle
    if hand_sign(pl) < 0 and title is not None:
        title.set_text(title.get_text() + " (left-handed: the court frame, mirrored x -> -x)")
    note = verdict_note(plausibility(d))
    for fig in figs.values():
        annotate_verdict(fig, note)
    return figs


def write_figures(d: Design, out_dir, *, provenance: dict, formats: tuple = ("png",)) -> list:
    """Save :func:`design_figures` into ``out_dir`` in ``formats``; the written paths."""
    import matplotlib.pyplot as plt

    from servelib.figures.style import save_figure

    written = []
    for label, fig in design_figures(d).items():
        written += save_figure(fig, out_dir, label, mode="physics", provenance=provenance, formats=formats)
        plt.close(fig)
    return written


def _cell(v) -> str:
    """A value of the design's tables: numbers at 4 significant digits, vectors in brackets."""
    if v is None:
        return "-"
    if isinstance(v, bool) or isinstance(v, str):
        return str(v).replace("|", "/")
    if isinstance(v, dict):
        return ", ".join(f"{k} = {_cell(x)}" for k, x in v.items()) or "-"
    if isinstance(v, (list, tuple, np.ndarray)):
        return "(" + ", ".join(_cell(x) for x in np.asarray(v, dtype=float).ravel().tolist()) + ")"
    return f"{float(v) + 0.0:.4g}"   # + 0.0: no "-0"


def design_tables_markdown(d: Design) -> str:
    """The design's tables as Markdown (the recording's "Table 1" tab): the request, the result
    (swing duration, speeds, bounce, net clearance) and the impact posture (each joint's angle,
    deg, with its range of motion and whether it is a stated input, :func:`impact_posture_inputs`,
    or the IK's)."""
    r, req = d.result, d.request
    f = r.launch.flight
    rq = req.as_dict()
    rows = ["# The design " + req.name, "", "## Request (SI units, fixed court frame)", "", "| input | value |",
            "|---|---|"]
    rows += [f"| {k} | {_cell(v)} |" for k, v in rq.items() if k != "player"]
    rows += [f"| player {k} | {_cell(v)} |" for k, v in rq["player"].items()]
    clearance = r.launch.judgement.net_clearance
    bounce = to_paper_frame(f.bounce_point[:2], req.player)
    rows += ["", "## Result", "", "| quantity | value | unit |", "|---|---|---|",
             f"| swing duration T | {_cell(r.t[-1])} | s |",
             f"| racket-head speed at impact | {_cell(np.linalg.norm(r.v_head[-1]))} | m/s |",
             f"| ball launch speed | {_cell(np.linalg.norm(r.launch.launch_velocity))} | m/s |",
             f"| bounce point (x, y), fixed court frame | {_cell(bounce)} | m |",
             f"| time from impact to bounce | {_cell(f.bounce_time)} | s |",
             f"| net clearance | {_cell(clearance)} | m |"]
    p = ik.IKParams.for_model(r.model)
    held = impact_posture_inputs(r, req.posture)
    how = {j: f"input ({e['origin']})" for j, e in held.items()}
    rows += ["", "## Impact posture", "", "| joint | angle at impact (deg) | range of motion (deg) | stated or IK |",
             "|---|---|---|---|"]
    rows += [f"| q{j} {label} | {_cell(np.rad2deg(r.q[-1, j - 1]))} | {_cell(np.rad2deg(p.lower[j - 1]))} to "
             f"{_cell(np.rad2deg(p.upper[j - 1]))} | {how.get(f'theta{j}', 'IK')} |" for j, label in enumerate(r.model.labels, 1)]
    return "\n".join(rows) + "\n"


def write_design_recording(d: Design, path, *, provenance: dict) -> Path:
    """``serve.rrd`` of the design (in the fixed court frame: a left-hander mirrored ``x -> -x``,
    :func:`court_recording_data`): the serve under its own name (coloured by its kind), with the
    ball's speed and bounce, the anatomical moments, the design's tables, the model parameters
    (every assumed or literature input, and the player) and the provenance."""
    from servelib import artifacts, ledger
    from servelib import recording as rec
    from servelib.figures.body import RacketFace
    from servelib.io import atomic_write_bytes

    name = re.sub(r"[^A-Za-z0-9_-]", "_", d.request.name)
    data = court_recording_data(artifacts.recording_data(d.result, kind=d.request.kind), d.request.player)
    params = {f"{stem}.{e.key}": e for stem, e in ledger.assumption_entries()}
    params.update({f"player.{k}": v for k, v in d.request.player.as_dict().items()})
    blob = rec.recording_bytes(name, {name: data}, "physics", (design_tables_markdown(d), params, provenance),
                               RacketFace.from_data(), CourtParams.from_data())
    out = atomic_write_bytes(Path(path), blob)
    rec.verify_rrd(out)
    return Path(out)


#: Characters per line of the verdict note under a design's figures.
NOTE_WIDTH = 110


def verdict_note(pl: dict) -> str:
    """The verdict as the figures show it: ``"Design: plausible"`` or ``"Design: NOT PLAUSIBLE"``
    and one reason a line (wrapped at :data:`NOTE_WIDTH` characters)."""
    import textwrap

    if pl["plausible"]:
        return "Design: plausible"
    lines = [f"Design: NOT PLAUSIBLE ({len(pl['reasons'])} reason{'s' if len(pl['reasons']) > 1 else ''})"]
    for why in pl["reasons"]:
        lines += textwrap.wrap("- " + why, NOTE_WIDTH, subsequent_indent="  ")
    return "\n".join(lines)


#: Font size (pt) of the verdict note and its line height (x the font size).
NOTE_FONT_PT, NOTE_LINE = 5.5, 1.35


def annotate_verdict(fig, note: str) -> None:
    """Put ``note`` (:func:`verdict_note`) in a band added under ``fig``'s axes: the figure grows by
    the band's height and its axes keep their size (the constrained layout is confined above it,
    axes placed by hand move up)."""
    from matplotlib.layout_engine import ConstrainedLayoutEngine

    from matplotlib.transforms import Bbox

    w, h = fig.get_size_inches()
    band = (note.count("\n") + 1.5) * NOTE_LINE * NOTE_FONT_PT / 72.0
    H = h + band
    anchors = [leg.get_bbox_to_anchor().transformed(fig.transFigure.inverted()) for leg in fig.legends]
    fig.set_size_inches(w, H)
    engine = fig.get_layout_engine()
    up = lambda y: (y * h + band) / H  # noqa: E731 - a figure fraction of the old height in the new
    if isinstance(engine, ConstrainedLayoutEngine):
        engine.set(rect=(0.0, band / H, 1.0, 1.0 - band / H))
    else:
        for ax in fig.axes:
            x0, y0, aw, ah = ax.get_position().bounds
            ax.set_position((x0, up(y0), aw, ah * h / H))
        for leg, bb in zip(fig.legends, anchors):
            leg.set_bbox_to_anchor(Bbox([[bb.x0, up(bb.y0)], [bb.x1, up(bb.y1)]]), transform=fig.transFigure)
    fig.text(0.01, (band - 0.25 * NOTE_LINE * NOTE_FONT_PT / 72.0) / H, note, ha="left", va="top",
             fontsize=NOTE_FONT_PT, family="monospace", linespacing=NOTE_LINE,
             color="black" if note.endswith(": plausible") else "firebrick", gid="servelib-verdict")


def write_design(d: Design, out, *, figures: bool = True, recording: bool = True, provenance: dict,
                 formats: tuple = ("png",)) -> list:
    """Write ``results.json``, the figures (``figures/``, in ``formats``) and ``serve.rrd`` of ``d``
    into ``out``."""
    import json

    from servelib.io import atomic_write_bytes, atomic_write_text

    out = Path(out)
    r, k = d.result, d.request.kind
    written = [atomic_write_text(out / "results.json", json.dumps(results(d, provenance), indent=1,
                                                                   allow_nan=False) + "\n")]
    if figures:
        written += write_figures(d, out / "figures", provenance=provenance, formats=formats)
    if recording:
        written.append(write_design_recording(d, out / "serve.rrd", provenance=provenance))
    return [Path(p) for p in written]


def command_line(req: ServeRequest) -> str:
    """The canonical command recorded in the artifacts."""
    return "servelib serve " + " ".join(f"{k}={v}" for k, v in req.as_dict().items()
                                        if v is not None and k != "speed_requested")


def design(request: ServeRequest, out, *, figures: bool = True, recording: bool = True, pdf: bool = False,
           progress=None, cross_check: bool = False) -> Design:
    """Solve ``request`` and publish its artifacts into ``out`` as one transaction
    (:class:`servelib.io.Publisher`): ``results.json``, ``figures/`` (``Angle7To10``,
    ``<kind>Serve3D``, ``torque7..10``; on another chain ``jointAngles``, ``<kind>Serve3D``,
    ``jointTorques``; with ``figures``) and ``serve.rrd`` (with
    ``recording``; PNG figures, and PDF too with ``pdf``). ``cross_check``: :func:`solve`'s. An
    impossible request raises before anything is written."""
    from servelib import io
    from servelib.provenance import fixed as provenance_of_run
    from servelib.provenance import provenance as make_provenance

    if out is None or not str(out).strip():
        raise InputError("--out must be a folder name")
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise InputError(f"--out {out} is not a folder")
    t0 = time.perf_counter()
    d = solve(request, progress=progress, cross_check=cross_check)
    prov = make_provenance(command_line(request))
    pub = io.Publisher(out, "--out").open(progress)
    try:
        with pipeline._stage("artifacts", d.timings, progress), provenance_of_run(prov):
            write_design(d, pub.new, figures=figures, recording=recording, provenance=prov,
                         formats=("pdf", "png") if pdf else ("png",))
        pub.commit({"made_by": command_line(request), "mode": "design", "kind": "design",
                    "inputs_sha256": prov["inputs_sha256"]})
    finally:
        pub.close()
    d.timings["total"] = time.perf_counter() - t0
    return d


def summary_line(d: Design) -> str:
    """One line for the terminal: what was designed and its headline numbers (court points in the
    fixed court frame, as the request gives them)."""
    r, req = d.result, d.request
    peak = np.max(np.abs(r.torques.tau), axis=0)
    b = to_paper_frame(r.launch.flight.bounce_point[:2], req.player)
    net = r.launch.judgement.net_clearance
    head = (f"{d.what} ({req.player.height:.2f} m, {req.player.mass:.0f} kg, {req.player.sex}, "
            f"{req.player.hand}-handed, {req.court} court): bounces at {_fmt_point(b)} m, clears the net by "
            f"{net * 1e3:.0f} mm; T = {r.T:.3f} s"
            f"{'' if r.law == laws.DEFAULT_LAW else f' ({r.law} law)'}, "
            f"hip {r.posture.ik.hip_height:.2f} m, racket head "
            f"{float(np.linalg.norm(r.posture.racket.v_racket_W)):.1f} m/s; ")
    said = "; " + verdict(plausibility(d))
    if r.model.presentation.paper:
        return head + f"peak |tau| theta6 {peak[5]:.1f}, theta7 {peak[6]:.1f}, theta8 {peak[7]:.1f} N m" + said
    rows = {row["quantity"]: row for row in literature_comparison(d)}
    parts = [f"{name} {rows[name + ' moment at MER']['model']:.1f}" for name in
             (n.replace("_", " ") for n in LITERATURE_MOMENTS) if name + " moment at MER" in rows]
    rise = "" if r.hip is None else f", hip drive {r.hip.h_impact - r.hip.h_start:.2f} m"
    return head + f"moments at MER {', '.join(parts)} N m{rise}" + said


def main_progress(line: str) -> None:
    print(line, file=sys.stderr, flush=True)
