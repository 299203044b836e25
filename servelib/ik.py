"""Impact posture by inverse kinematics (Sec. 4: the configuration q^(F); floor 3).

The paper says its impact configuration is "derived from the inverse-kinematics analysis" and that
the achieved racket normals have "dot products to the prescribed target directions exceeding 0.99"
(Sec. 4.3), but states no objective, weights, limits or solver. This module makes the IK a
documented optimisation:

.. math::

    \\min_{q,\\,h}\\ \\sum_i w_i (q_i - q^{ref}_i)^2 + w_h (h - h_0)^2

subject to

* racket-head centre at the impact point (Eq. 10): ``r_head(q) + (h - h_0) e_z = r_target``
  (body frame, 3 equalities; tolerance ``tol_position`` m);
* racket-face normal equal to the target (Eq. 9): ``n_rkt(q) . e_k = 0`` for the two unit vectors
  ``e_1, e_2`` orthogonal to ``n_target`` and ``n_rkt . n_target >= 0`` (a well-conditioned form of
  ``n_rkt = n_target``; reported as ``1 - dot <= tol_normal``);
* joint limits ``lower <= q <= upper`` (ranges of motion, ``data/ik.toml``);
* the grip angles theta_11, theta_12 fixed at their reference values (Sec. 4; another chain: its
  file's ``ik.fixed``, :meth:`IKParams.for_model`);
* hip height ``h`` (Sec. 2.1's external parameter ``r_hip``, vertical part only) free within
  ``[hip_lower, hip_upper]`` when ``hip_mode == "free"``, else fixed at the model's ``h_0``.

Gradients are analytic: the head Jacobian ``J_v`` (Eq. 11) and ``d n_rkt / d q_i = n_i x n_rkt``
(Eq. 12's axes); the hip moves every point by ``e_z``. Solver: ``scipy.optimize.minimize`` with
SLSQP (``ftol`` from the data), from several starting points (the reference clipped into the
bounds, then seeded random perturbations); the feasible solution of least cost is kept and polished
by Newton's method on the KKT conditions with its active bounds held (:func:`polish_kkt`), so that
the posture is the KKT point to round-off, not wherever SLSQP's ``ftol`` stopped it. A target no
start reaches raises :class:`~servelib.errors.SolverError` naming the violated constraint and by
how much.

Bounds that bind are reported (:attr:`IKResult.active_bounds`, :class:`ActiveBound`): a variable
within ``tol_active`` (rad, joints) or ``tol_active_hip`` (m, hip) of a bound counts as active, and
its KKT multiplier is recovered from the stationarity condition at the solution,

.. math::

    \\nabla f + J_{eq}^T \\lambda + \\sum_{i \\in A} s_i \\nu_i e_i = 0, \\qquad s_i = +1
    \\text{ (upper)},\\ -1 \\text{ (lower)},

solved in least squares for ``(lambda, nu)`` (the face-normal inequality is inactive at a solution:
``n_rkt . n_target = 1``). ``nu_i >= 0`` is the rate at which the optimal cost would fall if the
bound were relaxed (per rad or per m): ``nu_i > 0`` means the bound decides that coordinate.

Angles: radians in every function and result here (degrees only in ``data/ik.toml`` and in the
``*_deg`` helpers); lengths in metres. Body frame of Sec. 2 (origin on the ground below the hip).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np
from scipy.optimize import minimize

from servelib.errors import DataFileError, InputError, SolverError, as_finite_array, check_range
from servelib.impact import ImpactParams, RacketAtImpact, racket_from_ball
from servelib.kinematics import (N_JOINTS, ChainModel, check_q, forward_kinematics, head_jacobian,
                                 load_chain, perp_basis, to_body)
from servelib.params import load

HIP_MODES = ("free", "fixed")
#: Accepted deviation of ``|n_target_W|`` from 1 (numerical; the target is renormalised).
UNIT_TOL = 1e-6
_EZ = np.array([0.0, 0.0, 1.0])
#: Names of theta_1..theta_12 (Sec. 2.2), used when reporting active bounds.
JOINT_NAMES = (
    "torso lateral flexion", "torso anterior-posterior flexion", "torso axial torsion",
    "shoulder elevation/depression", "shoulder horizontal abduction/adduction",
    "humeral rotation about the clavicular axis", "elbow flexion/extension",
    "forearm pronation/supination", "wrist flexion/extension", "wrist radial/ulnar deviation",
    "grip angle alpha", "face inclination beta",
)
#: Variable name of the hip height in :class:`ActiveBound` (and results.json).
HIP_VARIABLE = "hip_height"

# Newton polish of the SLSQP solution on the KKT conditions (:func:`polish_kkt`); numerical
# settings, not physics. SLSQP stops on ``ftol`` of a cost that is flat at its minimum, so its
# posture is known only to ~1e-8 rad and follows last-bit round-off (another BLAS kernel moves it);
# Newton on the KKT system from there converges to the KKT point itself, a deterministic function
# of the inputs up to cond * eps.
#: Newton iterations of the polish (from an SLSQP point 2-3 suffice: quadratic convergence).
POLISH_MAX_ITERATIONS = 20
#: Converged after a Newton step below this (rad, m): the round-off floor of the KKT solve is
#: ~1e-14, so the iterate is then on the KKT point to that floor.
POLISH_STEP_TOLERANCE = 1e-12
#: Central-difference step (rad) of the constraint Hessians (differences of the analytic
#: Jacobians): O(h^2) ~ 1e-12 relative error, which changes only the convergence rate, never the
#: point (the KKT residual itself is evaluated with the analytic gradients).
POLISH_HESSIAN_STEP = 1e-6
#: A held bound whose multiplier has the wrong sign by more than this (cost units per rad or m)
#: means the SLSQP active set was not the optimal one: the polish is then not used.
POLISH_MULTIPLIER_TOLERANCE = 1e-8


@dataclass(frozen=True)
class IKParams:
    """Settings of :func:`solve_impact_posture` (build with :meth:`from_data`; every field is an
    entry of ``data/ik.toml`` or ``data/paper.toml``, so none has a default here).

    Attributes
    ----------
    convention : str
        Convention set of ``data/kinematics.toml`` the limits belong to (must equal the model's).
    q_ref : ndarray (n_joints,)
        Reference posture, rad (default: the paper's Figure-1 angles).
    weights : ndarray (n_joints,)
        Cost weights ``w_i`` (1, per rad^2).
    lower, upper : ndarray (n_joints,)
        Joint limits, rad.
    fixed : tuple of int
        Paper numbers of the joints held at ``q_ref`` (11, 12).
    hip_mode : {"free", "fixed"}
    hip_lower, hip_upper : float
        Bounds of the hip height when free, m.
    hip_weight : float
        ``w_h`` (1/m^2).
    tol_normal : float
        Required ``1 - n_rkt . n_target`` (1).
    tol_position : float
        Required ``|r_head - r_target|`` (m).
    ftol : float
        SLSQP ``ftol``.
    maxiter : int
        SLSQP iteration cap.
    tol_active : float
        Distance to a joint bound (rad) within which the bound counts as active.
    tol_active_hip : float
        Distance to a hip-height bound (m) within which it counts as active.
    n_starts : int
        Number of starting points.
    start_spread : float
        Standard deviation of the random start perturbations, rad.
    seed : int
        Seed of the start perturbations.
    """

    convention: str
    q_ref: np.ndarray
    weights: np.ndarray
    lower: np.ndarray
    upper: np.ndarray
    fixed: tuple
    hip_mode: str
    hip_lower: float
    hip_upper: float
    hip_weight: float
    tol_normal: float
    tol_position: float
    ftol: float
    maxiter: int
    tol_active: float
    tol_active_hip: float
    n_starts: int
    start_spread: float
    seed: int

    def __post_init__(self):
        q_ref = as_finite_array("q_ref", self.q_ref)
        if q_ref.ndim != 1 or q_ref.size < 1:
            raise InputError(f"q_ref must have shape (n_joints,) (rad), got {q_ref.shape}")
        n = q_ref.size
        for name in ("q_ref", "weights", "lower", "upper"):
            object.__setattr__(self, name, as_finite_array(name, getattr(self, name), shape=(n,)))
        if np.any(self.weights < 0):
            raise InputError(f"weights must be >= 0 (1/rad^2), got {self.weights.tolist()}")
        if np.any(self.lower > self.upper):
            bad = (np.flatnonzero(self.lower > self.upper) + 1).tolist()
            raise InputError(f"lower must be <= upper for every joint (rad); not so for theta{bad}")
        fixed = tuple(int(j) for j in self.fixed)
        if any(not 1 <= j <= n for j in fixed):
            raise InputError(f"fixed joints must be joint numbers in [1, {n}], got {fixed}")
        object.__setattr__(self, "fixed", fixed)
        fx = np.array(fixed, dtype=int) - 1
        out = (self.q_ref[fx] < self.lower[fx]) | (self.q_ref[fx] > self.upper[fx])
        if np.any(out):
            raise InputError(f"fixed joints {[fixed[i] for i in np.flatnonzero(out)]} have q_ref outside "
                             "[lower, upper]")
        if len(set(fixed)) >= n:
            raise InputError(f"fixed must leave at least one joint free, got all {n}: {fixed}")
        if self.hip_mode not in HIP_MODES:
            raise InputError(f"hip_mode must be one of {HIP_MODES}, got {self.hip_mode!r}")
        check_range("hip_lower", self.hip_lower, 0.0, None, "m")
        check_range("hip_upper", self.hip_upper, self.hip_lower, None, "m")
        check_range("hip_weight", self.hip_weight, 0.0, None, "1/m^2")
        check_range("tol_normal", self.tol_normal, 0.0, 1.0, lo_open=True)
        check_range("tol_position", self.tol_position, 0.0, 1.0, "m", lo_open=True)
        check_range("ftol", self.ftol, 0.0, 1.0, lo_open=True)
        check_range("tol_active", self.tol_active, 0.0, None, "rad", lo_open=True)
        check_range("tol_active_hip", self.tol_active_hip, 0.0, None, "m", lo_open=True)
        check_range("start_spread", self.start_spread, 0.0, np.pi, "rad")
        for name in ("maxiter", "n_starts"):
            v = getattr(self, name)
            if not isinstance(v, (int, np.integer)) or v < 1:
                raise InputError(f"{name} must be an integer >= 1, got {v!r}")

    @property
    def n_joints(self) -> int:
        """Number of joints of the chain these settings belong to."""
        return int(self.q_ref.size)

    @property
    def free(self) -> np.ndarray:
        """Zero-based joint-order indices of the joints the IK varies."""
        return np.setdiff1d(np.arange(self.n_joints), np.array(self.fixed, dtype=int) - 1)

    @classmethod
    def from_data(cls, convention: str | None = None, **overrides) -> "IKParams":
        """Read ``data/ik.toml`` (limits of ``convention``, default the kinematics default) and the
        reference posture (the Figure-1 angles of ``data/paper.toml``, a paper-mode input as Sec. 4
        starts the IK from the Figure-1 stance). ``overrides`` replace any field."""
        d = load("ik")
        kin = load("kinematics")
        names = sorted({k.split(".")[1] for k in d.keys("limits.")})
        convention = convention or kin.string("default.convention")
        if convention not in names:
            raise InputError(f"convention must be one of {names} (limits in ik.toml), got {convention!r}")
        L = f"limits.{convention}."
        kw = dict(
            convention=convention,
            q_ref=np.deg2rad(load("paper").array("figure1.q", "deg", (N_JOINTS,), -360, 360)),
            weights=np.array(d.array("objective.weights", "1", (N_JOINTS,), 0.0, 1e6)),
            lower=np.deg2rad(d.array(L + "lower", "deg", (N_JOINTS,), -360, 360)),
            upper=np.deg2rad(d.array(L + "upper", "deg", (N_JOINTS,), -360, 360)),
            fixed=tuple(int(j) for j in d.int_array("fixed.joints", "1", (2,), 1, N_JOINTS)),
            hip_mode=d.string("hip.mode", HIP_MODES),
            hip_lower=d.number("hip.lower", "m", 0.0, 3.0, lo_open=True),
            hip_upper=d.number("hip.upper", "m", 0.0, 3.0, lo_open=True),
            hip_weight=d.number("hip.weight", "1/m^2", 0.0, 1e6),
            **_numerical_settings(d),
        )
        kw.update(overrides)
        return cls(**kw)

    @classmethod
    def for_model(cls, model: ChainModel, posture: dict | None = None, **overrides) -> "IKParams":
        """The IK settings of ``model``'s chain: :meth:`from_data` for a chain whose per-joint inputs
        are the paper's (``chain.inputs = "paper"``, ``paper12``: bit for bit the same), else the
        chain file's ``[limits]``, ``[ik]`` and ``[ik.hip]`` (the hip bounds relative to the
        model's standing hip height ``model.standing_hip``, so a scaled player's chain gets scaled
        bounds; ``r_hip_B[2]`` for a model without one) with the numerical settings of
        ``data/ik.toml`` ([tolerance], [starts]). The stated impact posture of the file
        (:func:`posture_inputs`) is held exactly: each of its joints is fixed at its value, or at
        ``posture[name]`` (deg) when given."""
        spec = load_chain(model.name)
        if spec.string("chain.inputs", ("paper", "chain")) == "paper":
            if posture:
                raise InputError(f"chain {model.name!r} states no posture inputs at impact, got {sorted(posture)}")
            return cls.from_data(model.convention, **overrides)
        d = load("ik")
        n = model.n_joints
        fx = spec.entries["ik.fixed"].value if "ik.fixed" in spec else []
        nfx = len(fx) if isinstance(fx, list) else 0
        h0 = float(model.r_hip_B[2] if model.standing_hip is None else model.standing_hip)
        kw = dict(
            convention=model.convention,
            q_ref=np.deg2rad(spec.array("ik.reference", "deg", (n,), -360, 360)),
            weights=np.array(spec.array("ik.weights", "1", (n,), 0.0, 1e6)),
            lower=np.deg2rad(spec.array("limits.lower", "deg", (n,), -360, 360)),
            upper=np.deg2rad(spec.array("limits.upper", "deg", (n,), -360, 360)),
            fixed=tuple(int(j) for j in spec.int_array("ik.fixed", "1", (nfx,), 1, n)),
            hip_mode=spec.string("ik.hip.mode", HIP_MODES),
            hip_lower=h0 + spec.number("ik.hip.lower_above_standing", "m", -1.0, 1.0),
            hip_upper=h0 + spec.number("ik.hip.upper_above_standing", "m", -1.0, 1.0),
            hip_weight=spec.number("ik.hip.weight", "1/m^2", 0.0, 1e6),
            **_numerical_settings(d),
        )
        _hold_posture(kw, posture_inputs(model.name), posture, spec)
        kw.update(overrides)
        return cls(**kw)


@dataclass(frozen=True)
class PostureInput:
    """One stated angle of the impact posture (a chain file's ``[ik.inputs]``): the IK holds its
    joint at ``value_deg`` and does not vary it.

    Attributes
    ----------
    name : str
        The key (``wrist_flexion``), also the request key ``posture.<name>``.
    joint : int
        Joint number (1-based, chain order).
    label : str
        The joint's label.
    value_deg : float
        The stated angle, deg.
    lower_deg, upper_deg : float
        The joint's range of motion (``[limits]``), deg: the values a request may state.
    origin, source : str
        Where ``value_deg`` comes from (``paper`` / ``literature`` / ``assumption``) and why.
    """

    name: str
    joint: int
    label: str
    value_deg: float
    lower_deg: float
    upper_deg: float
    origin: str
    source: str


def posture_inputs(chain: str) -> dict:
    """The stated impact posture of chain ``chain`` (``data/chains/<chain>.toml`` ``[ik.inputs]``,
    the joints in ``[ik.input_joints]``): ``{name: PostureInput}`` in file order; empty for a chain
    that states none (``paper12``: its inputs are ``data/ik.toml``'s, which state none)."""
    spec = load_chain(chain)
    if spec.string("chain.inputs", ("paper", "chain")) == "paper":
        return {}
    names = [k.split(".", 2)[2] for k in spec.keys("ik.inputs.")]
    n = len(list(dict.fromkeys(int(k.split(".")[1]) for k in spec.keys("joint."))))
    lower = spec.array("limits.lower", "deg", (n,), -360, 360)
    upper = spec.array("limits.upper", "deg", (n,), -360, 360)
    labels = [spec.string(f"joint.{j}.label") for j in range(1, n + 1)]
    out = {}
    for name in names:
        if f"ik.input_joints.{name}" not in spec:
            raise DataFileError(f"{spec.path.name}: ik.inputs.{name} has no joint (ik.input_joints.{name})")
        j = spec.integer(f"ik.input_joints.{name}", "1", 1, n)
        if any(e.joint == j for e in out.values()):
            raise DataFileError(f"{spec.path.name}: joint {j} is stated twice in [ik.inputs]")
        lo, hi = float(lower[j - 1]), float(upper[j - 1])
        e = spec.entries[f"ik.inputs.{name}"]
        out[name] = PostureInput(name=name, joint=j, label=labels[j - 1],
                                 value_deg=spec.number(f"ik.inputs.{name}", "deg", lo, hi), lower_deg=lo,
                                 upper_deg=hi, origin=e.origin, source=e.source)
    extra = sorted(set(k.split(".", 2)[2] for k in spec.keys("ik.input_joints.")) - set(names))
    if extra:
        raise DataFileError(f"{spec.path.name}: ik.input_joints.{extra[0]} has no value in [ik.inputs]")
    return out


def posture_value(e: PostureInput, value) -> float:
    """``value`` (deg) as a float inside ``e``'s range of motion, else :class:`InputError` naming
    ``posture.<name>``, the range and the nearest allowed value."""
    v = float(as_finite_array(f"posture.{e.name}", value, shape=()))
    if not e.lower_deg <= v <= e.upper_deg:
        near = min(max(v, e.lower_deg), e.upper_deg)
        raise InputError(f"posture.{e.name} = {v:g} deg is outside the range of motion of joint {e.joint} "
                         f"({e.label}) [{e.lower_deg:g}, {e.upper_deg:g}] deg; the nearest allowed is "
                         f"posture.{e.name} = {near:g} deg")
    return v


def _hold_posture(kw: dict, inputs: dict, posture: dict | None, spec) -> None:
    """Fix the joints of ``inputs`` (:func:`posture_inputs`) in the IK settings ``kw`` at their
    stated values, or at ``posture[name]`` (deg; inside the joint's range, else :class:`InputError`
    naming the key, the range and the nearest allowed value). The file's ``ik.reference`` must
    repeat the stated values (:class:`DataFileError` otherwise)."""
    posture = dict(posture or {})
    bad = sorted(set(posture) - set(inputs))
    if bad:
        raise InputError(f"posture.{bad[0]} is not a posture input of this chain; allowed: {', '.join(inputs) or 'none'}")
    q_ref, fixed = np.array(kw["q_ref"], dtype=float), list(kw["fixed"])
    for name, e in inputs.items():
        if not np.isclose(np.rad2deg(q_ref[e.joint - 1]), e.value_deg, rtol=0.0, atol=1e-9):
            raise DataFileError(f"{spec.path.name}: ik.reference of joint {e.joint} is "
                                f"{np.rad2deg(q_ref[e.joint - 1]):g} deg, ik.inputs.{name} {e.value_deg:g} deg; "
                                "they must agree")
        v = posture_value(e, posture.get(name, e.value_deg))
        q_ref[e.joint - 1] = np.deg2rad(float(v))
        if e.joint not in fixed:
            fixed.append(e.joint)
    kw["q_ref"], kw["fixed"] = q_ref, tuple(sorted(fixed))


def _numerical_settings(d) -> dict:
    """The solver settings of ``data/ik.toml`` ([tolerance], [starts]) shared by every chain."""
    return dict(
        tol_normal=d.number("tolerance.normal", "1", 0.0, 1.0),
        tol_position=d.number("tolerance.position", "m", 0.0, 1.0),
        ftol=d.number("tolerance.slsqp_ftol", "1", 0.0, 1.0),
        maxiter=d.integer("tolerance.slsqp_maxiter", "1", 1, 100_000),
        tol_active=d.number("tolerance.active", "rad", 0.0, 1.0),
        tol_active_hip=d.number("tolerance.active_hip", "m", 0.0, 1.0),
        n_starts=d.integer("starts.count", "1", 1, 1000),
        start_spread=np.deg2rad(d.number("starts.spread", "deg", 0.0, 180.0)),
        seed=d.integer("starts.seed", "1", 0, 2**32 - 1),
    )


def chain_inputs(model: ChainModel) -> str:
    """Where ``model``'s per-joint inputs live: ``"paper"`` (``data/ik.toml``, ``data/trajectory.toml``,
    ``data/laws.toml``, in the paper's theta order) or ``"chain"`` (its own ``data/chains/<name>.toml``)."""
    return model.inputs


def joint_names(model: ChainModel) -> tuple:
    """Names of the joints in ``q`` order for reports: :data:`JOINT_NAMES` on a chain shown with the
    paper's names (``presentation.figures``), the chain's labels otherwise."""
    return JOINT_NAMES if model.presentation.paper else model.labels


@dataclass(frozen=True)
class ActiveBound:
    """One bound the impact posture sits on (within tolerance), with its KKT multiplier.

    Attributes
    ----------
    variable : str
        ``"theta_<j>"`` (paper joint number) or ``"hip_height"``.
    joint : int
        Paper joint number 1..12; 0 for the hip height.
    name : str
        Anatomical name of the coordinate (Sec. 2.2), or ``"hip height"``.
    side : {"lower", "upper"}
    bound : float
        The bound's value, rad (joints) or m (hip).
    value : float
        The solution's value, same unit.
    unit : {"rad", "m"}
    tolerance : float
        The "within tolerance of the bound" test used: ``|value - bound| <= tolerance`` (same unit).
    multiplier : float
        KKT multiplier ``nu`` of the bound (1/rad for joints, 1/m for the hip; the cost is
        dimensionless): the rate at which the optimal cost would fall were the bound relaxed.
        ``> 0``: the bound holds the coordinate; ``~0``: the coordinate merely rests on it.
    """

    variable: str
    joint: int
    name: str
    side: str
    bound: float
    value: float
    unit: str
    tolerance: float
    multiplier: float

    @property
    def bound_display(self) -> tuple:
        """``(value, unit)`` as tables print it: degrees for joints, metres for the hip."""
        return (float(np.rad2deg(self.bound)), "deg") if self.unit == "rad" else (float(self.bound), self.unit)

    def as_dict(self) -> dict:
        """The results.json record ``{"variable", "side", "bound", "unit"}`` (deg or m)."""
        b, u = self.bound_display
        return {"variable": self.variable, "side": self.side, "bound": b, "unit": u}

    def describe(self) -> str:
        """One line: variable, name, side, bound with unit, multiplier."""
        b, u = self.bound_display
        mu = "1/rad" if self.unit == "rad" else "1/m"
        who = self.variable if self.joint == 0 else f"{self.variable} ({self.name})"
        return f"{who} at its {self.side} bound {b:g} {u} (KKT multiplier {self.multiplier:.3g} {mu})"


@dataclass(frozen=True)
class IKStart:
    """Outcome of one starting point: SLSQP status and message, cost, residuals, feasibility."""

    q0: np.ndarray
    status: int
    message: str
    nit: int
    cost: float
    position_error: float
    normal_error: float
    feasible: bool


@dataclass(frozen=True)
class IKResult:
    """Impact posture found by :func:`solve_impact_posture` (body frame; rad, m).

    Attributes
    ----------
    q : ndarray (n_joints,)
        Joint angles, rad (theta_11, theta_12 at their fixed values).
    r_head_W : ndarray (3,)
        Racket-head centre at ``q`` with the solved hip height, m.
    n_rkt_W : ndarray (3,)
        Racket-face normal at ``q``.
    dot : float
        ``n_rkt . n_target``.
    normal_error : float
        ``1 - dot``.
    position_error : float
        ``|r_head - r_target|``, m.
    hip_height : float
        Hip height used (solved if ``hip_mode == "free"``), m.
    r_hip_B : ndarray (3,)
        Hip position, m (pass ``model_at_hip(model, result)`` downstream).
    active_bounds : tuple of ActiveBound
        Every bound the solution lies within tolerance of (joints in paper order, then the hip),
        with its KKT multiplier.
    tol_active, tol_active_hip : float
        The "within tolerance of a bound" tests used for :attr:`active_bounds` (rad, m).
    stationarity : float
        ``|grad f + J_eq^T lambda + sum_A s_i nu_i e_i|`` at the least-squares multipliers
        (same units as the cost gradient, 1/rad and 1/m): how well the reported active set and
        multipliers explain the solution (small against ``|grad f|`` at a KKT point).
    cost : float
        Objective at ``q`` (rad^2).
    status : int
        SLSQP exit status of the kept start (0 = success).
    message : str
    nit : int
        SLSQP iterations of the kept start.
    start : int
        Index of the kept start.
    starts : tuple of IKStart
        Every start's outcome.
    r_target_B, n_target_W : ndarray (3,)
        The targets.
    polish : KKTPolish or None
        The Newton-KKT polish of the kept start (:func:`polish_kkt`): its KKT residuals and
        iterations; ``None`` when it was not used (the result is then SLSQP's point).
    """

    q: np.ndarray
    r_head_W: np.ndarray
    n_rkt_W: np.ndarray
    dot: float
    normal_error: float
    position_error: float
    hip_height: float
    r_hip_B: np.ndarray
    active_bounds: tuple
    tol_active: float
    tol_active_hip: float
    stationarity: float
    cost: float
    status: int
    message: str
    nit: int
    start: int
    starts: tuple
    r_target_B: np.ndarray
    n_target_W: np.ndarray
    polish: "KKTPolish | None" = None

    @property
    def q_deg(self) -> np.ndarray:
        """``q`` in degrees (for tables)."""
        return np.rad2deg(self.q)

    @property
    def active_limits(self) -> tuple:
        """``((paper joint number, side), ...)`` of :attr:`active_bounds`; the hip as joint 0."""
        return tuple((b.joint, b.side) for b in self.active_bounds)


def model_at_hip(model: ChainModel, hip_height: float) -> ChainModel:
    """``model`` with its hip at height ``hip_height`` (m), keeping the hip's horizontal position."""
    h = check_range("hip_height", hip_height, 0.0, None, "m")
    r = np.array(model.r_hip_B, dtype=float)
    r[2] = h
    r.setflags(write=False)
    return dataclasses.replace(model, r_hip_B=r)


def max_reach(model: ChainModel) -> float:
    """Largest hip-to-head distance of the chain, m: the sum of the segment lengths (Eq. 10)."""
    return float(sum(model.lengths.values()))


class _Problem:
    """The IK problem in the SLSQP variables ``x = (q_free [, h])`` with cached FK."""

    def __init__(self, model, r_target, n_target, p: IKParams, q_ref):
        self.model, self.p, self.q_ref = model, p, q_ref
        self.r_t, self.n_t = r_target, n_target
        self.e1, self.e2 = perp_basis(n_target)
        self.free = p.free
        self.h0 = float(model.r_hip_B[2])
        self.hip = p.hip_mode == "free"
        self._x = None

    def q_h(self, x):
        q = self.q_ref.copy()
        q[self.free] = x[:len(self.free)]
        return q, (x[-1] if self.hip else self.h0)

    def _eval(self, x):
        if self._x is not None and np.array_equal(x, self._x):
            return
        q, h = self.q_h(x)
        s = forward_kinematics(self.model, q)
        self._x = x.copy()
        self.q, self.h, self.s = q, h, s
        self.r = s.r_head_W + (h - self.h0) * _EZ
        self.Jv = head_jacobian(self.model, s)[:, self.free]
        self.Jn = np.cross(s.axis_W, s.n_rkt_W).T[:, self.free]   # d n / d q_i = n_i x n

    def cost(self, x):
        q, h = self.q_h(x)
        d = (q - self.q_ref)[self.free]
        return float(np.sum(self.p.weights[self.free] * d * d) + self.p.hip_weight * (h - self.h0) ** 2)

    def cost_grad(self, x):
        q, h = self.q_h(x)
        g = 2.0 * self.p.weights[self.free] * (q - self.q_ref)[self.free]
        return np.append(g, 2.0 * self.p.hip_weight * (h - self.h0)) if self.hip else g

    def eq(self, x):
        self._eval(x)
        n = self.s.n_rkt_W
        return np.concatenate([self.r - self.r_t, [n @ self.e1, n @ self.e2]])

    def eq_jac(self, x):
        self._eval(x)
        J = np.vstack([self.Jv, self.e1 @ self.Jn, self.e2 @ self.Jn])
        if self.hip:
            J = np.hstack([J, np.array([[0.0], [0.0], [1.0], [0.0], [0.0]])])
        return J

    def ineq(self, x):
        self._eval(x)
        return np.array([self.s.n_rkt_W @ self.n_t])

    def ineq_jac(self, x):
        self._eval(x)
        J = (self.n_t @ self.Jn)[None, :]
        return np.hstack([J, [[0.0]]]) if self.hip else J

    def bounds(self):
        b = list(zip(self.p.lower[self.free], self.p.upper[self.free]))
        return b + [(self.p.hip_lower, self.p.hip_upper)] if self.hip else b

    def residuals(self, x):
        self._eval(x)
        return float(np.linalg.norm(self.r - self.r_t)), float(1.0 - self.s.n_rkt_W @ self.n_t)


def find_active_bounds(prob: "_Problem", x) -> tuple:
    """Bounds active at the SLSQP point ``x`` and their KKT multipliers (module docstring).

    A free joint within ``tol_active`` rad, or the free hip within ``tol_active_hip`` m, of a bound
    is active. The multipliers ``(lambda, nu)`` solve the stationarity condition
    ``grad f + J_eq^T lambda + sum_A s_i nu_i e_i = 0`` in least squares (``numpy.linalg.lstsq``;
    ``s_i = +1`` upper, ``-1`` lower), the face-normal inequality being inactive at a solution.

    Returns
    -------
    (tuple of ActiveBound, float)
        The active bounds (free joints in paper order, then the hip) and the stationarity residual.
    """
    p = prob.p
    x = np.asarray(x, dtype=float)
    q, h = prob.q_h(x)
    names = joint_names(prob.model)
    cand = []   # (index in x, variable, joint, name, side, bound, value, unit, tolerance)
    for k, j in enumerate(prob.free):
        for side, b in (("lower", p.lower[j]), ("upper", p.upper[j])):
            if abs(q[j] - b) <= p.tol_active:
                cand.append((k, f"theta_{j + 1}", int(j + 1), names[j], side, float(b), float(q[j]), "rad",
                             p.tol_active))
    if prob.hip:
        for side, b in (("lower", p.hip_lower), ("upper", p.hip_upper)):
            if abs(h - b) <= p.tol_active_hip:
                cand.append((len(x) - 1, HIP_VARIABLE, 0, "hip height", side, float(b), float(h), "m",
                             p.tol_active_hip))
    g = prob.cost_grad(x)
    E = np.zeros((len(x), len(cand)))
    for c, row in enumerate(cand):
        E[row[0], c] = 1.0 if row[4] == "upper" else -1.0
    M = np.hstack([prob.eq_jac(x).T, E])
    sol = np.linalg.lstsq(M, -g, rcond=None)[0]
    nu = sol[M.shape[1] - len(cand):]
    out = tuple(ActiveBound(variable=v, joint=jn, name=nm, side=sd, bound=b, value=val, unit=u, tolerance=tol,
                            multiplier=float(m))
                for (_, v, jn, nm, sd, b, val, u, tol), m in zip(cand, nu))
    return out, float(np.linalg.norm(M @ sol + g))


@dataclass(frozen=True)
class KKTPolish:
    """Outcome of :func:`polish_kkt`.

    Attributes
    ----------
    x : ndarray
        The polished point in the solver variables ``(q_free [, h])``.
    multipliers : ndarray (5,)
        Equality multipliers ``lambda`` (position x, y, z; normal e_1, e_2).
    held : tuple of int
        Indices into ``x`` of the variables held on a bound.
    bound_multipliers : ndarray
        ``s_i nu_i = -(grad f + J^T lambda)_i`` of the held variables (``nu_i >= 0``).
    stationarity : float
        ``|grad f + J^T lambda|`` over the variables not held (1/rad, 1/m).
    constraint : float
        ``|c(x)|`` of the five equality constraints (m and 1).
    step : float
        Largest component of the last Newton step (rad, m).
    iterations : int
    """

    x: np.ndarray
    multipliers: np.ndarray
    held: tuple
    bound_multipliers: np.ndarray
    stationarity: float
    constraint: float
    step: float
    iterations: int


def _held_bounds(prob: "_Problem", x):
    """Lower and upper bound vectors of ``x`` and the masks of the variables within the active
    tolerances of their lower / upper bound."""
    p = prob.p
    lo, hi = p.lower[prob.free], p.upper[prob.free]
    tol = np.full(len(prob.free), p.tol_active)
    if prob.hip:
        lo, hi = np.append(lo, p.hip_lower), np.append(hi, p.hip_upper)
        tol = np.append(tol, p.tol_active_hip)
    at_lo = np.abs(x - lo) <= tol
    at_hi = (np.abs(x - hi) <= tol) & ~at_lo
    return lo, hi, at_lo, at_hi


def _hessian_diag(prob: "_Problem") -> np.ndarray:
    w = 2.0 * prob.p.weights[prob.free]
    return np.append(w, 2.0 * prob.p.hip_weight) if prob.hip else w


def polish_kkt(prob: "_Problem", x) -> KKTPolish | None:
    """Newton's method on the KKT conditions of the IK from the SLSQP point ``x``, with the bounds
    SLSQP left active (within ``tol_active`` / ``tol_active_hip``) held exactly on them.

    The system, for the variables not held (held ones get ``dx_i = 0``)::

        [H   J^T] [dx    ]   [-grad f]         H = grad^2 f + sum_k lambda_k grad^2 c_k
        [J   0  ] [lambda] = [-c     ]

    with ``J`` the analytic equality Jacobian (:meth:`_Problem.eq_jac`: Eq. 11's head Jacobian and
    ``d n / d q_i = a_i x n``) and the constraint Hessians by central differences of it
    (:data:`POLISH_HESSIAN_STEP`, joint directions only: the constraints are linear in the hip).
    At most :data:`POLISH_MAX_ITERATIONS` iterations, converged after a step below
    :data:`POLISH_STEP_TOLERANCE`. The face-normal inequality is inactive at a solution (``n_rkt .
    n_target = 1``). Returns ``None`` (the caller keeps ``x``) when Newton does not converge, would
    take a variable out of its range, or a held bound's multiplier has the wrong sign.
    """
    x = np.array(x, dtype=float)
    lo, hi, at_lo, at_hi = _held_bounds(prob, x)
    held = at_lo | at_hi
    x = np.where(at_lo, lo, np.where(at_hi, hi, x))
    nx, nj = x.size, len(prob.free)
    D = _hessian_diag(prob)
    J = prob.eq_jac(x)
    rows = np.flatnonzero(~held)
    lam = np.linalg.lstsq(J[:, rows].T, -prob.cost_grad(x)[rows], rcond=None)[0]
    step, it = np.inf, 0
    while it < POLISH_MAX_ITERATIONS and step > POLISH_STEP_TOLERANCE:
        it += 1
        g, c, J = prob.cost_grad(x), prob.eq(x), prob.eq_jac(x)
        H = np.diag(D)
        for j in range(nj):
            xp, xm = x.copy(), x.copy()
            xp[j] += POLISH_HESSIAN_STEP
            xm[j] -= POLISH_HESSIAN_STEP
            H[:, j] += lam @ (prob.eq_jac(xp) - prob.eq_jac(xm)) / (2.0 * POLISH_HESSIAN_STEP)
        H = 0.5 * (H + H.T)
        m = c.size
        K = np.zeros((nx + m, nx + m))
        K[:nx, :nx], K[:nx, nx:], K[nx:, :nx] = H, J.T, J
        rhs = np.concatenate([-g, -c])
        hv = np.flatnonzero(held)   # a held variable stays on its bound: its row becomes dx_i = 0
        K[hv, :] = 0.0
        K[hv, hv] = 1.0
        rhs[hv] = 0.0
        try:
            sol = np.linalg.solve(K, rhs)
        except np.linalg.LinAlgError:
            return None
        if not np.all(np.isfinite(sol)):
            return None
        dx, lam = sol[:nx], sol[nx:]
        dx[hv] = 0.0   # exactly: the LU solve may leave round-off there, which would push x off its bound
        x = x + dx
        step = float(np.max(np.abs(dx)))
        if np.any((x < lo) | (x > hi)):
            return None
    if not step <= POLISH_STEP_TOLERANCE:
        return None
    g, c, J = prob.cost_grad(x), prob.eq(x), prob.eq_jac(x)
    z = g + J.T @ lam
    if np.any(at_lo & (z < -POLISH_MULTIPLIER_TOLERANCE)) or np.any(at_hi & (z > POLISH_MULTIPLIER_TOLERANCE)):
        return None
    return KKTPolish(x=x, multipliers=lam, held=tuple(int(i) for i in np.flatnonzero(held)),
                     bound_multipliers=-z[held], stationarity=float(np.linalg.norm(z[~held])),
                     constraint=float(np.linalg.norm(c)), step=step, iterations=it)


def _check_targets(r_head_target_B, n_target_W):
    r = as_finite_array("r_head_target_B", r_head_target_B, shape=(3,))
    n = as_finite_array("n_target_W", n_target_W, shape=(3,))
    nn = np.linalg.norm(n)
    if not abs(nn - 1.0) <= UNIT_TOL:
        raise InputError(f"n_target_W must be a unit vector (| |n| - 1 | <= {UNIT_TOL:g}), got norm {nn:g}")
    return r, n / nn


def solve_impact_posture(model: ChainModel, r_head_target_B, n_target_W, params: IKParams,
                         q_ref=None, q0=None) -> IKResult:
    """Impact posture: the least-cost joint angles putting the racket head at ``r_head_target_B``
    with face normal ``n_target_W`` (Sec. 4's ``q^(F)``; Eqs. 9, 10; module docstring).

    Parameters
    ----------
    model : ChainModel
        The chain; its convention must equal ``params.convention``; its hip height is ``h_0``.
    r_head_target_B : array_like (3,)
        Racket-head centre at impact, body frame, m (court points: convert with ``to_body``).
    n_target_W : array_like (3,)
        Unit target face normal (from ``servelib.impact.racket_from_ball(...).n_face_W``).
    params : IKParams
    q_ref : array_like (n_joints,), optional
        Reference posture, rad; default ``params.q_ref``. The fixed joints keep these values.
    q0 : array_like (n_joints,), optional
        First starting point, rad (default ``q_ref`` clipped into the bounds); further starts are
        random perturbations of ``q_ref``.

    Returns
    -------
    IKResult

    Raises
    ------
    InputError
        Malformed targets or postures, or a convention mismatch.
    SolverError
        No start meets both tolerances; the message names the violated constraint(s), the best
        residuals and the SLSQP status.
    """
    if model.convention != params.convention:
        raise InputError(f"params.convention ({params.convention!r}) must equal the model's "
                         f"({model.convention!r}): the joint limits depend on the axes")
    r_t, n_t = _check_targets(r_head_target_B, n_target_W)
    q_ref = params.q_ref.copy() if q_ref is None else np.array(check_q(q_ref, "q_ref", model.n_joints), dtype=float)
    NJ = model.n_joints
    if params.n_joints != NJ:
        raise InputError(f"params are for {params.n_joints} joints but the chain {model.name!r} has {NJ}")
    if q_ref.shape != (NJ,):
        raise InputError(f"q_ref must have shape ({NJ},) (rad), got {q_ref.shape}")
    fx = np.array(params.fixed, dtype=int) - 1
    out = (q_ref[fx] < params.lower[fx]) | (q_ref[fx] > params.upper[fx])
    if np.any(out):
        raise InputError(f"q_ref of the fixed joints must lie within [lower, upper] (rad); theta"
                         f"{[params.fixed[i] for i in np.flatnonzero(out)]} do not")
    # Reach check before solving: the head can be at most max_reach from the hip.
    hip_xy = np.asarray(model.r_hip_B, dtype=float)
    hz = (params.hip_lower, params.hip_upper) if params.hip_mode == "free" else (hip_xy[2], hip_xy[2])
    dz = np.clip(r_t[2], *hz) - r_t[2]
    gap = float(np.hypot(np.linalg.norm(r_t[:2] - hip_xy[:2]), dz)) - max_reach(model)
    if gap > 0:
        raise SolverError(f"position constraint infeasible: r_head_target_B {r_t.round(3).tolist()} m is "
                          f"{gap:.3f} m beyond the chain's reach {max_reach(model):.3f} m from the hip "
                          f"(hip height in [{hz[0]:g}, {hz[1]:g}] m)")
    prob = _Problem(model, r_t, n_t, params, q_ref)
    lo, hi = params.lower[prob.free], params.upper[prob.free]
    rng = np.random.default_rng(params.seed)
    first = np.clip(q_ref if q0 is None else np.array(check_q(q0, "q0", NJ), float), params.lower, params.upper)
    if first.shape != (NJ,):
        raise InputError(f"q0 must have shape ({NJ},) (rad), got {first.shape}")
    h_start = float(np.clip(r_t[2] - (forward_kinematics(model, first).r_head_W[2] - prob.h0),
                            params.hip_lower, params.hip_upper))
    cons = [{"type": "eq", "fun": prob.eq, "jac": prob.eq_jac},
            {"type": "ineq", "fun": prob.ineq, "jac": prob.ineq_jac}]
    starts, xs = [], []
    for k in range(params.n_starts):
        qs = first if k == 0 else np.clip(q_ref + rng.normal(0.0, params.start_spread, NJ),
                                          params.lower, params.upper)
        x0 = qs[prob.free]
        if prob.hip:
            x0 = np.append(x0, h_start)
        res = minimize(prob.cost, x0, jac=prob.cost_grad, method="SLSQP", bounds=prob.bounds(),
                       constraints=cons, options={"ftol": params.ftol, "maxiter": params.maxiter})
        x = np.asarray(res.x, dtype=float)
        # SLSQP may step a hair outside the bounds; clip and re-evaluate honestly.
        x[:len(lo)] = np.clip(x[:len(lo)], lo, hi)
        if prob.hip:
            x[-1] = np.clip(x[-1], params.hip_lower, params.hip_upper)
        pe, ne = prob.residuals(x)
        ok = pe <= params.tol_position and ne <= params.tol_normal
        starts.append(IKStart(q0=qs, status=int(res.status), message=str(res.message), nit=int(res.nit),
                              cost=prob.cost(x), position_error=pe, normal_error=ne, feasible=bool(ok)))
        xs.append(x)
    feas = [i for i, s in enumerate(starts) if s.feasible]
    if not feas:
        best = min(range(len(starts)), key=lambda i: (starts[i].position_error / params.tol_position
                                                       + starts[i].normal_error / params.tol_normal))
        b = starts[best]
        failed = []
        if b.position_error > params.tol_position:
            failed.append(f"position |r_head - r_target| = {b.position_error:.3g} m > {params.tol_position:g} m")
        if b.normal_error > params.tol_normal:
            failed.append(f"normal 1 - n_rkt.n_target = {b.normal_error:.3g} > {params.tol_normal:g}")
        raise SolverError(f"impact-posture IK failed from all {len(starts)} starts; best start {best}: "
                          + "; ".join(failed) + f" (SLSQP status {b.status}: {b.message})")
    i = min(feas, key=lambda j: starts[j].cost)
    x = xs[i]
    polish = polish_kkt(prob, x)
    if polish is not None:
        pe, ne = prob.residuals(polish.x)
        if pe <= params.tol_position and ne <= params.tol_normal:
            x = polish.x
        else:
            polish = None
    q, h = prob.q_h(x)
    s = forward_kinematics(model, q)
    r_head = s.r_head_W + (h - prob.h0) * _EZ
    active, stationarity = find_active_bounds(prob, x)
    dot = float(s.n_rkt_W @ n_t)
    r_hip = np.array(model.r_hip_B, dtype=float)
    r_hip[2] = h
    return IKResult(q=q, r_head_W=r_head, n_rkt_W=s.n_rkt_W, dot=dot, normal_error=1.0 - dot,
                    position_error=float(np.linalg.norm(r_head - r_t)), hip_height=float(h),
                    r_hip_B=r_hip, active_bounds=active, tol_active=params.tol_active,
                    tol_active_hip=params.tol_active_hip, stationarity=stationarity, cost=prob.cost(x),
                    status=starts[i].status, message=starts[i].message, nit=starts[i].nit, start=i,
                    starts=tuple(starts), r_target_B=r_t, n_target_W=n_t, polish=polish)


@dataclass(frozen=True)
class ServePosture:
    """One serve's impact stage: the targets from the ball and the impact model, and the IK result.

    Attributes
    ----------
    serve, mode : str
        ``"flat" | "slice" | "kick"``; ``"paper" | "physics"`` (the mode of the ball launch).
    impact_point_C : ndarray (3,)
        Racket-head target in the court frame, m (the launch's impact point).
    impact_point_B : ndarray (3,)
        The same in the body frame, m.
    launch_velocity_W, spin_W : ndarray (3,)
        The ball launch the targets were derived from (m/s, rad/s).
    racket : servelib.impact.RacketAtImpact
        Face normal target ``n_face_W`` and racket-head velocity ``v_racket_W``.
    ik : IKResult
    model : ChainModel
        The chain with its hip at the solved height (for FK, trajectory and dynamics downstream).
    """

    serve: str
    mode: str
    impact_point_C: np.ndarray
    impact_point_B: np.ndarray
    launch_velocity_W: np.ndarray
    spin_W: np.ndarray
    racket: RacketAtImpact
    ik: IKResult
    model: ChainModel


def solve_serves(model: ChainModel, launches: dict, params: IKParams, impact_params=None) -> dict:
    """Impact postures for several serves: ``{serve: ServePosture}``.

    For each launch (``servelib.aero.serve_launches(mode)``: court-frame ``impact_point``,
    ``launch_velocity``, ``spin``), the face-normal target is
    ``servelib.impact.racket_from_ball(v, w, impact_params).n_face_W`` and the head target is the
    impact point in the body frame (``to_body``); then :func:`solve_impact_posture`.
    """
    ip = ImpactParams.from_data() if impact_params is None else impact_params
    out = {}
    for serve, L in launches.items():
        rk = racket_from_ball(L.launch_velocity, L.spin, ip)
        r_B = to_body(model, L.impact_point)
        res = solve_impact_posture(model, r_B, rk.n_face_W, params)
        out[serve] = ServePosture(serve=serve, mode=L.mode, impact_point_C=np.array(L.impact_point),
                                  impact_point_B=np.asarray(r_B), launch_velocity_W=np.array(L.launch_velocity),
                                  spin_W=np.array(L.spin), racket=rk, ik=res,
                                  model=model_at_hip(model, res.hip_height))
    return out


#: Within this (deg) a printed angle counts as sitting on a limit in :func:`audit_paper_postures`
#: (Table 1 prints two decimals).
ON_LIMIT_DEG = 0.005
#: :func:`audit_paper_postures` judges the limits of theta_1..theta_10 only: theta_11, theta_12 are
#: the grip angles, fixed inputs (Sec. 4).
AUDIT_JOINTS = 10


def audit_paper_postures(model_by_convention: dict, postures_deg: dict, ball_directions: dict,
                         target_normals: dict | None = None, impact_point_B=None,
                         params_by_convention: dict | None = None, serve_of: dict | None = None):
    """Evaluate the paper's own postures (Table 1, Figure 1) under each convention set.

    Parameters
    ----------
    model_by_convention : dict
        ``{convention: ChainModel}``.
    postures_deg : dict
        ``{name: q (12,) in degrees}``, e.g. ``figure1``, ``flat``, ``kick``, ``slice``.
    ball_directions : dict
        ``{serve: launch velocity (3,)}`` (any length; normalised here).
    target_normals : dict, optional
        ``{serve: our unit face-normal target}`` (from the impact model).
    impact_point_B : array_like (3,), optional
        Racket-head target, body frame, m.
    params_by_convention : dict, optional
        ``{convention: IKParams}`` for the joint limits; default ``IKParams.from_data(convention)``.
    serve_of : dict, optional
        Serve a posture is compared with; default the posture's own name, ``figure1 -> flat``.

    Returns
    -------
    pandas.DataFrame
        One row per (convention, posture): head position (m, hip at the model's height), the hip
        height that would put the head at the impact height, horizontal head miss, dot products and
        angles (deg) of ``n_rkt`` with the ball direction and with our target normal, the smallest
        margin to a joint limit over theta_1..theta_10 (deg, negative = outside) and its joint, the
        violated limits, and the margins of theta_3 and theta_7 with on-limit flags.
    """
    import pandas as pd

    serve_of = {"figure1": "flat", **(serve_of or {})}
    rows = []
    for conv, model in model_by_convention.items():
        p = (params_by_convention or {}).get(conv) or IKParams.from_data(conv)
        lo, hi = np.rad2deg(p.lower), np.rad2deg(p.upper)
        for name, q_deg in postures_deg.items():
            q_deg = as_finite_array(f"postures_deg[{name!r}]", q_deg, shape=(N_JOINTS,))
            s = forward_kinematics(model, np.deg2rad(q_deg))
            serve = serve_of.get(name, name)
            n = s.n_rkt_W
            row = {"convention": conv, "posture": name, "serve": serve,
                   "head_x": s.r_head_W[0], "head_y": s.r_head_W[1], "head_z": s.r_head_W[2]}
            if impact_point_B is not None:
                ip = as_finite_array("impact_point_B", impact_point_B, shape=(3,))
                row["head_miss_xy"] = float(np.linalg.norm(s.r_head_W[:2] - ip[:2]))
                row["hip_for_impact"] = float(model.r_hip_B[2] + ip[2] - s.r_head_W[2])
            if serve in ball_directions:
                b = _unit_vec(ball_directions[serve])
                row["dot_ball"] = float(n @ b)
                row["angle_ball_deg"] = float(np.degrees(np.arccos(np.clip(n @ b, -1, 1))))
            if target_normals and serve in target_normals:
                t = _unit_vec(target_normals[serve])
                row["dot_target"] = float(n @ t)
                row["angle_target_deg"] = float(np.degrees(np.arccos(np.clip(n @ t, -1, 1))))
            margin = np.minimum(q_deg - lo, hi - q_deg)[:AUDIT_JOINTS]
            j = int(np.argmin(margin))
            row["min_margin_deg"] = float(margin[j])
            row["min_margin_joint"] = j + 1
            row["violations"] = ", ".join(
                f"t{i + 1} {'+' if q_deg[i] > hi[i] else '-'}{max(q_deg[i] - hi[i], lo[i] - q_deg[i]):.2f}"
                for i in range(AUDIT_JOINTS) if q_deg[i] > hi[i] or q_deg[i] < lo[i])
            for k in (3, 7):
                row[f"t{k}_margin_deg"] = float(margin[k - 1])
                row[f"t{k}_on_limit"] = bool(abs(margin[k - 1]) <= ON_LIMIT_DEG)
            rows.append(row)
    return pd.DataFrame(rows)


def _unit_vec(v):
    v = as_finite_array("direction", v, shape=(3,))
    n = np.linalg.norm(v)
    if n == 0:
        raise InputError("direction must be a non-zero vector (|v| > 0), got (0, 0, 0)")
    return v / n


# ---- N impact postures at once: Newton on the KKT conditions, SLSQP as the fallback ----------------
#: Newton iterations of :func:`solve_impact_postures` before a posture goes to the fallback.
NEWTON_MAX_ITERATIONS = 40
#: A bound multiplier of the wrong sign by more than this (cost units per rad or m) releases the
#: bound in :func:`solve_impact_postures`' active set.
NEWTON_MULTIPLIER_TOLERANCE = 1e-10


@dataclass(frozen=True)
class ImpactPostures:
    """Result of :func:`solve_impact_postures` for N postures.

    ``q`` (N, n_joints) rad; ``hip_height`` (N,) m; ``converged`` (N,) bool (Newton met the
    tolerances of ``data/ik.toml`` with a consistent active set); ``fallback`` (N,) bool (solved by
    :func:`solve_impact_posture` instead); ``iterations`` (N,) Newton iterations;
    ``position_error`` m and ``normal_error`` (1 - n.n_target) (N,).
    """

    q: np.ndarray
    hip_height: np.ndarray
    converged: np.ndarray
    fallback: np.ndarray
    iterations: np.ndarray
    position_error: np.ndarray
    normal_error: np.ndarray


def _constraints_batch(model, x, q_ref, r_t, e1, e2, free, h0):
    """Equality constraints ``c`` (N, 5) of the IK (as :meth:`_Problem.eq`) and their analytic
    Jacobian (N, 5, nf + 1) at ``x = (q_free, h)`` (N, nf + 1)."""
    n = x.shape[0]
    q = np.broadcast_to(q_ref, (n, q_ref.size)).copy()
    q[:, free] = x[:, :-1]
    s = forward_kinematics(model, q)
    r = s.r_head_W.copy()
    r[:, 2] += x[:, -1] - h0
    nr = s.n_rkt_W
    Jv = head_jacobian(model, s)[:, :, free]
    Jn = np.swapaxes(np.cross(s.axis_W, nr[:, None, :]), 1, 2)[:, :, free]
    c = np.concatenate([r - r_t, np.sum(nr * e1, -1)[:, None], np.sum(nr * e2, -1)[:, None]], axis=1)
    J = np.zeros((n, 5, len(free) + 1))
    J[:, :3, :-1] = Jv
    J[:, 2, -1] = 1.0
    J[:, 3, :-1] = np.einsum("ni,nij->nj", e1, Jn)
    J[:, 4, :-1] = np.einsum("ni,nij->nj", e2, Jn)
    return c, J


def solve_impact_postures(model: ChainModel, r_target_B, n_target_W, params: IKParams, x0_q, x0_h,
                          weights=None, fallback: bool = True) -> ImpactPostures:
    """Impact postures of N targets at once: the IK problem of :func:`solve_impact_posture`.

    Minimise ``sum_i w_i (theta_i - theta_ref,i)^2 + w_h (h - h_0)^2`` over the free joints and the
    hip height ``h``, subject to ``r_head(q) + (h - h_0) e_z = r_target`` (Eq. 10), ``n_rkt . e1 =
    n_rkt . e2 = 0`` (Eq. 9; ``e1, e2`` complete ``n_target``) and the joint and hip ranges.

    Method: Newton's method on the KKT conditions (the linear system of :func:`polish_kkt`: exact
    constraint Jacobians, constraint Hessians by central differences of them with step
    :data:`POLISH_HESSIAN_STEP`), every posture one matrix of a batched ``numpy.linalg.solve``, with a
    primal-dual active set on the bounds: a free variable that would leave its range is put on it,
    an active bound whose multiplier has the wrong sign (by more than
    :data:`NEWTON_MULTIPLIER_TOLERANCE`) is released. Converged: constraint residuals within
    ``params.tol_position`` / ``tol_normal``, a Newton step below :data:`POLISH_STEP_TOLERANCE` and
    every bound multiplier of the right sign, within :data:`NEWTON_MAX_ITERATIONS`. Newton finds
    the KKT point near its start, so the start should be a solved posture of a nearby target (the
    Sobol' study starts every sample at its serve's nominal posture). With ``fallback`` the
    others are solved one by one by :func:`solve_impact_posture` (multistart SLSQP, KKT polish).

    Parameters
    ----------
    model : ChainModel
    r_target_B : (N, 3) m, body frame; n_target_W : (N, 3) unit.
    params : IKParams
        Ranges, fixed joints, hip settings and tolerances.
    x0_q : (N, n_joints) or (n_joints,) rad; x0_h : (N,) or float, m
        Starting postures and hip heights.
    weights : (N, n_joints) or (n_joints,), optional
        Cost weights per posture (1/rad^2); default ``params.weights``.

    Returns
    -------
    ImpactPostures
    """
    if model.convention != params.convention:
        raise InputError(f"params.convention ({params.convention!r}) must equal the model's "
                         f"({model.convention!r}): the joint limits depend on the axes")
    r_t = np.atleast_2d(as_finite_array("r_target_B", r_target_B))
    nt = np.atleast_2d(as_finite_array("n_target_W", n_target_W))
    if r_t.shape[1:] != (3,) or nt.shape != r_t.shape:
        raise InputError(f"r_target_B and n_target_W must have shape (N, 3), got {r_t.shape} and {nt.shape}")
    if np.any(np.abs(np.linalg.norm(nt, axis=1) - 1.0) > UNIT_TOL):
        raise InputError(f"n_target_W must be unit vectors (| |n| - 1 | <= {UNIT_TOL:g})")
    N, NJ = r_t.shape[0], model.n_joints
    W = np.broadcast_to(np.asarray(params.weights if weights is None else weights, float), (N, NJ))
    free = params.free
    nf = len(free)
    nv = nf + 1
    q_ref = params.q_ref
    h0 = float(model.r_hip_B[2])
    e1, e2 = perp_basis(nt)
    lo = np.append(params.lower[free], params.hip_lower)
    hi = np.append(params.upper[free], params.hip_upper)
    hipw = params.hip_weight if params.hip_mode == "free" else 0.0
    x = np.empty((N, nv))
    x[:, :-1] = np.broadcast_to(np.asarray(x0_q, float), (N, NJ))[:, free]
    x[:, -1] = np.broadcast_to(np.asarray(x0_h, float), (N,))
    x = np.clip(x, lo, hi)
    fixed_h = params.hip_mode != "free"
    if fixed_h:
        x[:, -1] = h0
    act_lo = np.abs(x - lo) <= params.tol_active
    act_hi = (np.abs(x - hi) <= params.tol_active) & ~act_lo
    if fixed_h:
        act_lo[:, -1] = True
    Wf = np.concatenate([W[:, free], np.full((N, 1), hipw)], axis=1)
    lam = np.zeros((N, 5))
    done = np.zeros(N, bool)
    its = np.zeros(N, int)
    eps = POLISH_HESSIAN_STEP
    xref = np.append(q_ref[free], h0)
    for it in range(NEWTON_MAX_ITERATIONS):
        todo = np.flatnonzero(~done)
        if todo.size == 0:
            break
        xs, ls = x[todo], lam[todo]
        args = (q_ref, r_t[todo], e1[todo], e2[todo], free, h0)
        c, J = _constraints_batch(model, xs, *args)
        g = 2.0 * Wf[todo] * (xs - xref)
        H = np.zeros((todo.size, nv, nv))
        H[:, np.arange(nv), np.arange(nv)] = 2.0 * Wf[todo]
        for j in range(nf):  # constraints are linear in h: only the joint directions
            xp, xm = xs.copy(), xs.copy()
            xp[:, j] += eps
            xm[:, j] -= eps
            Jp = _constraints_batch(model, xp, *args)[1]
            Jm = _constraints_batch(model, xm, *args)[1]
            H[:, :, j] += np.einsum("nk,nkv->nv", ls, (Jp - Jm) / (2.0 * eps))
        H = 0.5 * (H + np.swapaxes(H, 1, 2))
        act = act_lo[todo] | act_hi[todo]
        K = np.zeros((todo.size, nv + 5, nv + 5))
        K[:, :nv, :nv] = H
        K[:, :nv, nv:] = np.swapaxes(J, 1, 2)
        K[:, nv:, :nv] = J
        rhs = np.concatenate([-g, -c], axis=1)
        # an active variable stays on its bound: its stationarity row becomes dx_i = 0
        ai, aj = np.nonzero(act)
        K[ai, aj, :] = 0.0
        K[ai, aj, aj] = 1.0
        rhs[ai, aj] = 0.0
        try:
            sol = np.linalg.solve(K, rhs[..., None])[..., 0]
        except np.linalg.LinAlgError:
            sol = np.full_like(rhs, np.nan)
        dx, lam_new = sol[:, :nv], sol[:, nv:]
        bad = ~np.all(np.isfinite(sol), axis=1)
        dx[bad] = 0.0
        xn = xs + dx
        # bounds: put a leaving variable on its bound
        below, above = (xn < lo) & ~act, (xn > hi) & ~act
        xn = np.clip(xn, lo, hi)
        al, ah = act_lo[todo] | below, act_hi[todo] | above
        # multipliers of the active bounds: z = grad f + J^T lambda (>= 0 on a lower, <= 0 on an upper)
        z = g + np.einsum("nkv,nk->nv", J, lam_new)
        small = np.max(np.abs(dx), axis=1) <= POLISH_STEP_TOLERANCE
        wrong = (al & (z < -NEWTON_MULTIPLIER_TOLERANCE)) | (ah & (z > NEWTON_MULTIPLIER_TOLERANCE))
        if fixed_h:
            wrong[:, -1] = False
        release = small & wrong.any(axis=1)
        for r in np.flatnonzero(release):  # release the worst bound of each posture
            score = np.where(al[r], -z[r], 0.0) + np.where(ah[r], z[r], 0.0)
            score[~wrong[r]] = -np.inf
            k = int(np.argmax(score))
            al[r, k] = ah[r, k] = False
        x[todo], lam[todo] = xn, lam_new
        act_lo[todo], act_hi[todo] = al, ah
        its[todo] = it + 1
        cn = _constraints_batch(model, xn, *args)[0]
        pe = np.linalg.norm(cn[:, :3], axis=1)
        ok = small & ~release & ~bad & ~below.any(1) & ~above.any(1) & (pe <= params.tol_position)
        ok &= np.max(np.abs(cn[:, 3:]), axis=1) <= np.sqrt(2.0 * params.tol_normal)
        done[todo[ok]] = True
    q = np.broadcast_to(q_ref, (N, NJ)).copy()
    q[:, free] = x[:, :-1]
    h = x[:, -1].copy()
    s = forward_kinematics(model, q)
    r = s.r_head_W.copy()
    r[:, 2] += h - h0
    pe = np.linalg.norm(r - r_t, axis=1)
    ne = 1.0 - np.sum(s.n_rkt_W * nt, axis=1)
    conv = done & (pe <= params.tol_position) & (ne <= params.tol_normal)
    fb = np.zeros(N, bool)
    if fallback:
        for i in np.flatnonzero(~conv):
            res = solve_impact_posture(model, r_t[i], nt[i], dataclasses.replace(params, weights=np.asarray(W[i])))
            q[i], h[i], pe[i], ne[i] = res.q, res.hip_height, res.position_error, res.normal_error
            fb[i] = True
    return ImpactPostures(q=q, hip_height=h, converged=conv, fallback=fb, iterations=its, position_error=pe,
                          normal_error=ne)
