"""Cubic joint trajectories from the preparation posture to impact: the KKT problem of Section 4.

Model (Sec. 4.1-4.3; angles in rad, time in s)
----------------------------------------------
* Cubic law per joint in the normalised time ``s = t/T`` (Eq. ``cubic_norm``)::

      theta_i(s) = theta_i^I + c1_i s + c2_i s^2 + c3_i s^3,
      dtheta_i/dt = (c1_i + 2 c2_i s + 3 c3_i s^2) / T,   d2theta_i/dt2 = (2 c2_i + 6 c3_i s) / T^2.

* Final posture (Eq. ``pos_constraint``): ``c1 + c2 + c3 = Delta theta = theta^F - theta^I``, used
  to eliminate ``c3``; then ``dtheta/dt(T) = (3 Delta theta - 2 c1 - c2) / T``.
* Frozen joints (theta11, theta12, Sec. 4): ``c1 = c2 = c3 = 0`` and ``Delta theta = 0`` (an
  :class:`~servelib.errors.InputError` if the final posture moves them).
* Impact velocity (Eq. ``vel_constraint_vec``): ``J(q^F) dq/dt(T) = v_target`` with ``J`` the
  racket-head translational Jacobian (:func:`servelib.kinematics.head_jacobian`, m/rad). With
  ``x = [c1_f; c2_f]`` (the ``n_f`` free joints) this is the linear constraint ``A x = b``::

      A = -(1/T) [2 J_f, J_f]                (3 x 2 n_f, m/(s rad))
      b = v_target - (3/T) J_f Delta theta_f  (3,, m/s)

* For fixed ``T``: ``min |c1|^2 + |c2|^2`` s.t. ``A x = b`` (Sec. 4.3). With the Lagrangian
  ``L = x.x + lambda.(A x - b)`` the KKT conditions are the linear system::

      [[2 I, A^T], [A, 0]] [x; lambda] = [0; b]

  (unique solution iff ``A`` has full row rank 3, i.e. ``rank J_f = 3``). Its solution is the
  minimum-norm solution ``x = A^+ b``, so ``x`` is affine in ``T``: ``x(T) = M^+ (3 J_f Delta
  theta_f - T v_target)`` with ``M = [2 J_f, J_f]``.

The same problem is also solved with cvxpy + OSQP (:func:`solve_kkt_osqp`) as an independent check;
:func:`plan_swing` requires the two to agree.

The swing duration ``T`` is not identified by the constraints (the residual is flat in ``T``,
Sec. 4.3, :func:`sweep_T`); :func:`choose_T` applies the stated rule of ``data/trajectory.toml``.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from servelib.errors import DataFileError, InputError, SolverError, as_finite_array, check_range
from servelib.kinematics import N_JOINTS, ChainModel, check_q, forward_kinematics, head_jacobian, load_chain
from servelib.params import DataFile, load

#: Numerical (not physical) tolerances, stated here once.
RANK_RTOL = 1e-9          #: rank(J_f) < 3 if sigma_min / sigma_max < RANK_RTOL (SVD of J_f)
FROZEN_ATOL = 1e-9        #: |Delta theta| (rad) above which a frozen joint counts as moved
RESIDUAL_RTOL = 1e-8      #: closed-form residual allowed, relative to max(1, |v_target|) m/s
AGREEMENT_RTOL = 1e-6     #: |x_osqp - x_kkt| / |x_kkt| allowed in plan_swing
SWING_RULES = ("min_kinetic_effort",)
#: Joints frozen when a caller passes no ``free`` mask: theta11, theta12, the grip angles Sec. 4
#: holds fixed (``data/trajectory.toml`` ``joints.frozen`` says the same for the pipeline).
DEFAULT_FROZEN = (11, 12)


#: The group of measured subjects (``data/literature.toml`` descriptor ``group``) of each sex.
SEX_GROUP = {"male": "men", "female": "women"}


def measured_peak_speeds(sex: str = "male") -> dict:
    """The measured peak joint speeds of Fleisig, Nicholls, Elliott & Escamilla 2003
    (``data/literature.toml`` [fleisig2003.peak_speed.<group>]) for a player of ``sex``:
    ``{motion: (deg/s, group, key)}``, the value of the sex's group (``men`` / ``women``) where the
    source gives one, else the pooled group mean (the same for both sexes)."""
    if sex not in SEX_GROUP:
        raise InputError(f"sex must be one of {tuple(SEX_GROUP)}, got {sex!r}")
    lit = load("literature")
    out = {}
    for group in ("pooled", SEX_GROUP[sex]):
        for key in lit.keys(f"fleisig2003.peak_speed.{group}."):
            if lit.descriptor(key, "group") != group:
                raise DataFileError(f"{lit.path.name}: key '{key}' names group "
                                    f"'{lit.descriptor(key, 'group')}' under [fleisig2003.peak_speed.{group}]")
            out[key.split(".")[-1]] = (lit.number(key, "deg/s", 0.0, 1e5), group, key)
    return out


# --------------------------------------------------------------------------------------------
# Parameters
# --------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class TrajectoryParams:
    """Inputs of the trajectory stage (``data/trajectory.toml``).

    Attributes
    ----------
    q_initial : ndarray (n_joints,)
        Preparation posture theta^I, rad (degrees in the data file).
    free : ndarray (n_joints,) of bool
        Joints that take part in the optimisation (not frozen; Sec. 4 freezes theta11, theta12).
    T_min, T_max : float
        Interval for the swing duration, s (Sec. 4.3).
    rule : str
        Rule choosing ``T`` in ``[T_min, T_max]`` (:data:`SWING_RULES`).
    sweep_T : ndarray
        T grid of the flatness sweep, s.
    extrapolation : float
        How far beyond ``[0, T]`` :func:`evaluate` accepts ``t``, s.
    osqp_eps_abs, osqp_eps_rel : float
        OSQP absolute / relative tolerances (numerical settings).
    osqp_max_iter : int
        OSQP iteration limit.
    physiology : dict
        ``name -> (peak speed rad/s, joint numbers tuple)`` (Fleisig, Nicholls, Elliott & Escamilla
        2003, Sports Biomech 2(1):51-64; ``data/literature.toml``) for the player's ``sex``: the
        value of the sex's group where the source gives one, else the pooled value.
    sex : str
        ``"male"`` or ``"female"``: whose measured speeds ``physiology`` holds.
    physiology_group : dict
        ``name -> "men" | "women" | "pooled"``: the group each value of ``physiology`` is of.
    physiology_sign : dict
        ``name -> +1 | -1 | 0``: the measured motion's positive sense on its joints (``+1`` the
        joint's positive sense, ``-1`` the opposite, ``0`` a magnitude: the chain file's
        ``physiology.sign``, 0 where it gives none).
    """

    q_initial: np.ndarray
    free: np.ndarray
    T_min: float
    T_max: float
    rule: str
    sweep_T: np.ndarray
    extrapolation: float
    osqp_eps_abs: float = 1e-10
    osqp_eps_rel: float = 1e-10
    osqp_max_iter: int = 100_000
    physiology: dict | None = None
    sex: str = "male"
    physiology_group: dict | None = None
    physiology_sign: dict | None = None

    def __post_init__(self):
        q = as_finite_array("q_initial", self.q_initial)
        if q.ndim != 1:
            raise InputError(f"q_initial must have shape (n_joints,) (rad), got {q.shape}")
        n = q.size
        object.__setattr__(self, "q_initial", q.copy())
        free = np.asarray(self.free, dtype=bool)
        if free.shape != (n,):
            raise InputError(f"q_initial ({n} joints, rad) and the free mask ({free.shape}) must have one entry "
                             "per joint of the chain")
        object.__setattr__(self, "free", free)
        check_range("T_min", self.T_min, 0.0, None, "s", lo_open=True)
        check_range("T_max", self.T_max, self.T_min, None, "s")
        if self.rule not in SWING_RULES:
            raise InputError(f"rule must be one of {SWING_RULES}, got {self.rule!r}")
        check_range("extrapolation", self.extrapolation, 0.0, None, "s")
        check_range("osqp_eps_abs", self.osqp_eps_abs, 0.0, None, lo_open=True)
        check_range("osqp_eps_rel", self.osqp_eps_rel, 0.0, None, lo_open=True)
        if int(self.osqp_max_iter) < 1:
            raise InputError(f"osqp_max_iter must be an integer >= 1, got {self.osqp_max_iter!r}")
        for name in ("q_initial", "free"):
            getattr(self, name).setflags(write=False)

    @property
    def n_joints(self) -> int:
        """Number of joints of the chain these settings belong to."""
        return int(self.q_initial.size)

    @classmethod
    def from_data(cls, data: DataFile | None = None, *, joints: DataFile | None = None,
                  n_joints: int = N_JOINTS, **overrides) -> "TrajectoryParams":
        """Read ``data/trajectory.toml`` (the measured peak speeds of ``physiology`` from
        ``data/literature.toml`` [fleisig2003.peak_speed]); ``overrides`` replace any field.

        ``joints``: the file holding the per-joint inputs (``preparation.q_initial``,
        ``joints.frozen``, ``physiology.joints``) of a chain of ``n_joints`` joints (default: the
        trajectory file itself, the paper's chain); :meth:`for_model` passes a chain's file.
        ``sex`` (``"male"`` default, or ``"female"``): whose measured peak speeds ``physiology``
        holds (:func:`measured_peak_speeds`), and so whose caps the laws apply."""
        d = data if data is not None else load("trajectory")
        dj = d if joints is None else joints
        N = int(n_joints)
        fz = dj.entries["joints.frozen"].value if "joints.frozen" in dj else []
        nfz = len(fz) if isinstance(fz, list) else 0
        frozen = dj.int_array("joints.frozen", "1", (nfz,), 1, N)
        free = np.ones(N, dtype=bool)
        free[frozen - 1] = False
        n = d.integer("swing_time.sweep_n", "1", 2, 10_000)
        speeds_sex = overrides.pop("sex", "male")
        speeds = measured_peak_speeds(speeds_sex)
        phys, groups, signs = {}, {}, {}
        for nm, (ref, group, lkey) in speeds.items():
            key = f"physiology.joints.{nm}"
            if key not in dj:
                raise DataFileError(f"{dj.path.name}: missing key '{key}' (joint numbers 1..{N} "
                                    f"of literature.toml {lkey})")
            jl = dj.entries[key].value
            if not isinstance(jl, list) or not jl:
                raise DataFileError(f"{dj.path.name}: key '{key}' must be a non-empty list of joint numbers "
                                    f"1..{N}, got {jl!r}")
            jt = tuple(int(j) for j in dj.int_array(key, "1", (len(jl),), 1, N))
            phys[nm], groups[nm] = (np.deg2rad(ref), jt), group
            sk = f"physiology.sign.{nm}"
            signs[nm] = dj.integer(sk, "1", -1, 1) if sk in dj else 0
        t_lo, t_hi = d.number("swing_time.T_min", "s", 0.01, 5.0), d.number("swing_time.T_max", "s", 0.01, 5.0)
        s_lo, s_hi = d.number("swing_time.sweep_min", "s", 0.01, 5.0), d.number("swing_time.sweep_max", "s", 0.01, 5.0)
        for (a, b), (ka, kb) in (((t_lo, t_hi), ("T_min", "T_max")), ((s_lo, s_hi), ("sweep_min", "sweep_max"))):
            if not a < b:
                raise DataFileError(f"{d.path.name}: swing_time.{ka} ({a:g} s) must be below swing_time.{kb} ({b:g} s)")
        kw = dict(
            q_initial=np.deg2rad(dj.array("preparation.q_initial", "deg", (N,), -360, 360)),
            free=free,
            T_min=t_lo,
            T_max=t_hi,
            rule=d.string("swing_time.rule", SWING_RULES),
            sweep_T=np.linspace(s_lo, s_hi, n),
            extrapolation=d.number("evaluation.extrapolation", "s", 0.0, 1.0),
            physiology=phys,
            sex=speeds_sex,
            physiology_group=groups,
            physiology_sign=signs,
        )
        kw.update(overrides)
        return cls(**kw)

    @classmethod
    def for_model(cls, model: ChainModel, **overrides) -> "TrajectoryParams":
        """The trajectory settings of ``model``'s chain: :meth:`from_data` for the paper's inputs
        (``chain.inputs = "paper"``: the same object as ``from_data()``), else ``data/trajectory.toml``'s
        swing-time and evaluation settings with the chain file's preparation posture, frozen joints
        and speed mapping (``data/chains/<name>.toml``)."""
        spec = load_chain(model.name)
        if spec.string("chain.inputs", ("paper", "chain")) == "paper":
            return cls.from_data(**overrides)
        return cls.from_data(joints=spec, n_joints=model.n_joints, **overrides)


# --------------------------------------------------------------------------------------------
# The KKT problem
# --------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class KKTSolution:
    """Solution of the fixed-``T`` quadratic program of Sec. 4.3.

    Attributes
    ----------
    c1, c2, c3 : ndarray (n_joints,)
        Cubic coefficients, rad (zero on frozen joints; ``c3 = Delta theta - c1 - c2``).
    multipliers : ndarray (3,)
        Lagrange multipliers ``lambda`` of ``A x = b`` with ``L = x.x + lambda.(A x - b)``,
        rad^2 s/m.
    residual : float
        ``|J dq/dt(T) - v_target|``, m/s (evaluated from the coefficients).
    objective : float
        ``|c1|^2 + |c2|^2``, rad^2.
    cond : float
        2-norm condition number of the KKT matrix ``[[2I, A^T], [A, 0]]``.
    status : str
        ``"solved"`` (closed form) or the solver's status (``"optimal"`` for OSQP).
    solver : str
        ``"closed_form"`` or ``"cvxpy/OSQP"``.
    seconds : float
        Wall time of the solve (information only).
    """

    c1: np.ndarray
    c2: np.ndarray
    c3: np.ndarray
    multipliers: np.ndarray
    residual: float
    objective: float
    cond: float
    status: str
    solver: str
    seconds: float = float("nan")

    @property
    def x(self) -> np.ndarray:
        """All coefficients ``[c1; c2; c3]`` (36,), rad."""
        return np.concatenate([self.c1, self.c2, self.c3])


def _check_problem(J, delta_theta, v_target, T, free):
    """Validate the inputs of the fixed-T problem; return them as arrays (see :func:`solve_kkt`)."""
    delta = as_finite_array("delta_theta", delta_theta)
    if delta.ndim != 1:
        raise InputError(f"delta_theta must have shape (n_joints,) (rad), got {delta.shape}")
    n = delta.size
    J = as_finite_array("J", J, shape=(3, n))
    v = as_finite_array("v_target", v_target, shape=(3,))
    T = check_range("T", T, 0.0, None, "s", lo_open=True)
    free = _default_free(None, n) if free is None else np.asarray(free)
    if free.shape != (n,) or free.dtype != bool:
        raise InputError(f"free must be a boolean mask of shape ({n},), got {free.dtype} {free.shape}")
    moved = ~free & (np.abs(delta) > FROZEN_ATOL)
    if moved.any():
        js = (np.flatnonzero(moved) + 1).tolist()
        raise InputError(f"delta_theta must be 0 (|.| <= {FROZEN_ATOL:g} rad) on the frozen joints; "
                         f"theta{js} move by {np.rad2deg(delta[moved]).round(6).tolist()} deg")
    Jf = J[:, free]
    sv = np.linalg.svd(Jf, compute_uv=False) if Jf.shape[1] else np.zeros(1)
    if sv.size < 3 or sv[0] <= 0 or sv[-1] < RANK_RTOL * sv[0]:
        rank = int(np.sum(sv > RANK_RTOL * sv[0])) if sv[0] > 0 else 0
        raise SolverError(
            f"J restricted to the {int(free.sum())} free joints has rank {rank} < 3 (singular values "
            f"{np.array2string(sv, precision=3)} m/rad; tolerance sigma_min/sigma_max >= {RANK_RTOL:g}): "
            "the racket head cannot move in some direction, the impact-velocity constraint has no exact "
            "solution; no least-squares fallback")
    return Jf, delta, v, T, free


def kkt_system(Jf, delta_f, v, T):
    """The constraint ``A x = b`` and the KKT matrix of Sec. 4.3 for free-joint data.

    ``A = -(1/T) [2 J_f, J_f]`` (3 x 2n_f), ``b = v - (3/T) J_f Delta theta_f`` (m/s) from
    ``J_f dq/dt(T) = v``, ``dq/dt(T) = (3 Delta theta - 2 c1 - c2)/T``; ``K = [[2I, A^T], [A, 0]]``.
    Leading axes broadcast: ``Jf`` ``(..., 3, n_f)``, ``delta_f`` ``(..., n_f)``, ``v`` ``(..., 3)``,
    ``T`` ``(...)`` give ``A`` ``(..., 3, 2n_f)``, ``b`` ``(..., 3)``, ``K`` ``(..., 2n_f+3, 2n_f+3)``
    (one ``J`` and a grid of ``T`` ``(nT,)``, as :func:`sweep_T`; or one problem per sample).
    """
    T = np.asarray(T, dtype=float)[..., None, None]
    Jf = np.asarray(Jf, dtype=float)
    M = np.concatenate([2.0 * Jf, Jf], axis=-1)
    A = -M / T
    b = v - 3.0 * np.einsum("...ij,...j->...i", Jf, delta_f) / T[..., 0]
    n = M.shape[-1]
    K = np.zeros(A.shape[:-2] + (n + 3, n + 3))
    K[..., :n, :n] = 2.0 * np.eye(n)
    K[..., :n, n:] = np.swapaxes(A, -1, -2)
    K[..., n:, :n] = A
    return A, b, K


def _coefficients(x, delta, free):
    """Full (12,) c1, c2, c3 from the free-joint unknowns ``x = [c1_f; c2_f]`` (Eq. pos_constraint)."""
    nf = int(free.sum())
    c1 = np.zeros(x.shape[:-1] + (free.size,))
    c2 = np.zeros_like(c1)
    c1[..., free] = x[..., :nf]
    c2[..., free] = x[..., nf:]
    c3 = np.where(free, delta - c1 - c2, 0.0)
    return c1, c2, c3


def kkt_coefficients(J, delta_theta, v_target, T, free):
    """The closed-form solution of the fixed-``T`` QP of Sec. 4.3 for problems on leading axes.

    Solves ``[[2I, A^T], [A, 0]] [x; lambda] = [0; b]`` (:func:`kkt_system`) with one batched
    ``numpy.linalg.solve``; no validation (:func:`solve_kkt` validates one problem and calls this).

    Parameters
    ----------
    J : array (..., 3, n_joints)
        Racket-head Jacobians at ``q^F``, m/rad.
    delta_theta : array (..., n_joints)
        ``theta^F - theta^I``, rad (0 on the frozen joints).
    v_target : array (..., 3)
        Racket-head velocities at impact, m/s.
    T : float or array (...)
        Swing durations, s, ``> 0``.
    free : bool array (n_joints,)
        Joints in the optimisation (the same for every problem).

    Returns
    -------
    c1, c2, c3 : ndarray (..., n_joints)
        Coefficients of Eq. 22, rad (0 on the frozen joints).
    lam : ndarray (..., 3)
        Multipliers of the impact-velocity rows.
    x : ndarray (..., 2 n_free)
        The unknowns ``[c1_f; c2_f]``.
    K : ndarray (..., 2 n_free + 3, 2 n_free + 3)
        The KKT matrices.
    """
    free = np.asarray(free, dtype=bool)
    J = np.asarray(J, dtype=float)
    delta = np.asarray(delta_theta, dtype=float)
    A, b, K = kkt_system(J[..., free], delta[..., free], np.asarray(v_target, dtype=float), T)
    n = A.shape[-1]
    rhs = np.concatenate([np.zeros(b.shape[:-1] + (n,)), b], axis=-1)
    sol = np.linalg.solve(K, rhs[..., None])[..., 0]
    c1, c2, c3 = _coefficients(sol[..., :n], delta, free)
    return c1, c2, c3, sol[..., n:], sol[..., :n], K


def _impact_residual(J, c1, c2, c3, v, T):
    """``|J dq/dt(T) - v|`` (m/s) with ``dq/dt(T) = (c1 + 2c2 + 3c3)/T`` (independent of A, b)."""
    qd_T = (c1 + 2.0 * c2 + 3.0 * c3) / np.asarray(T, dtype=float)[..., None]
    return np.linalg.norm(qd_T @ J.T - v, axis=-1)


def solve_kkt(J, delta_theta, v_target, T, free=None) -> KKTSolution:
    """Closed-form solution of the fixed-``T`` QP of Sec. 4.3 via its linear KKT system.

    Parameters
    ----------
    J : array (3, 12)
        Racket-head translational Jacobian at ``q^F``, m/rad (Eq. vel_constraint_vec).
    delta_theta : array (n_joints,)
        ``theta^F - theta^I``, rad (Eq. pos_constraint).
    v_target : array (3,)
        Racket-head velocity at impact, m/s (world frame).
    T : float
        Swing duration, s, ``> 0``.
    free : bool array (n_joints,), optional
        Joints in the optimisation; default all but theta11, theta12 (Sec. 4).

    Returns
    -------
    KKTSolution
        Solves ``[[2I, A^T], [A, 0]] [x; lambda] = [0; b]`` with ``A``, ``b`` of :func:`kkt_system`.

    Raises
    ------
    InputError
        Non-finite or mis-shaped inputs, ``T <= 0``, a frozen joint with ``Delta theta != 0``.
    SolverError
        ``rank J_f < 3`` (SVD, :data:`RANK_RTOL`) or a residual above :data:`RESIDUAL_RTOL`.
    """
    t0 = time.perf_counter()
    Jf, delta, v, T, free = _check_problem(J, delta_theta, v_target, T, free)
    c1, c2, c3, lam, x, K = kkt_coefficients(J, delta, v, T, free)
    seconds = time.perf_counter() - t0
    res = float(_impact_residual(J, c1, c2, c3, v, T))
    if not np.isfinite(res) or res > RESIDUAL_RTOL * max(1.0, float(np.linalg.norm(v))):
        raise SolverError(f"closed-form KKT solve: impact-velocity residual {res:.3e} m/s exceeds "
                          f"{RESIDUAL_RTOL:g} x max(1, |v_target|)")
    return KKTSolution(c1, c2, c3, lam, res, float(x @ x), float(np.linalg.cond(K)),
                       "solved", "closed_form", seconds)


def solve_kkt_osqp(J, delta_theta, v_target, T, free=None, params: TrajectoryParams | None = None,
                   *, eps_abs: float | None = None, eps_rel: float | None = None,
                   max_iter: int | None = None) -> KKTSolution:
    """The same QP as :func:`solve_kkt`, solved with cvxpy and OSQP (an independent check).

    ``min sum_squares(x)`` s.t. ``A x == b``; ``solver=cp.OSQP`` with ``eps_abs``, ``eps_rel``
    (default ``params.osqp_eps_*``, 1e-10), ``max_iter`` (default 100000) and solution polishing on
    (``polishing=True``, OSQP >= 1.0's name of ``polish``). Multipliers are cvxpy's dual values of the
    equality, whose sign convention is that of :class:`KKTSolution`.

    Raises
    ------
    InputError, SolverError
        As :func:`solve_kkt`; :class:`SolverError` also for any status but ``"optimal"``.
    """
    import cvxpy as cp

    p = params if params is not None else TrajectoryParams.from_data()
    eps_abs = p.osqp_eps_abs if eps_abs is None else eps_abs
    eps_rel = p.osqp_eps_rel if eps_rel is None else eps_rel
    max_iter = p.osqp_max_iter if max_iter is None else int(max_iter)
    t0 = time.perf_counter()
    Jf, delta, v, T, free = _check_problem(J, delta_theta, v_target, T, free)
    A, b, K = kkt_system(Jf, delta[free], v, T)
    x = cp.Variable(A.shape[1])
    con = A @ x == b
    prob = cp.Problem(cp.Minimize(cp.sum_squares(x)), [con])
    try:
        prob.solve(solver=cp.OSQP, eps_abs=eps_abs, eps_rel=eps_rel, max_iter=max_iter, polishing=True)
    except cp.error.SolverError as exc:
        raise SolverError(f"OSQP failed: {exc}") from exc
    seconds = time.perf_counter() - t0
    if prob.status != cp.OPTIMAL or x.value is None:
        raise SolverError(f"OSQP status '{prob.status}' (expected 'optimal'; eps_abs={eps_abs:g}, "
                          f"eps_rel={eps_rel:g}, max_iter={max_iter})")
    xv = np.asarray(x.value, dtype=float)
    c1, c2, c3 = _coefficients(xv, delta, free)
    res = float(_impact_residual(J, c1, c2, c3, v, T))
    return KKTSolution(c1, c2, c3, np.asarray(con.dual_value, dtype=float).reshape(3), res,
                       float(xv @ xv), float(np.linalg.cond(K)), str(prob.status), "cvxpy/OSQP", seconds)


def relative_difference(a: KKTSolution, b: KKTSolution) -> float:
    """``|x_a - x_b| / |x_b|`` over all coefficients ``[c1; c2; c3]`` (1)."""
    return float(np.linalg.norm(a.x - b.x) / max(np.linalg.norm(b.x), np.finfo(float).tiny))


# --------------------------------------------------------------------------------------------
# The swing
# --------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Trajectory:
    """A planned swing (Sec. 4): the cubic of Eq. cubic_norm for each joint.

    Attributes
    ----------
    T : float
        Swing duration, s.
    q_I, q_F : ndarray (n_joints,)
        Initial and final postures, rad.
    c1, c2, c3 : ndarray (n_joints,)
        Coefficients, rad: properties, those of the closed-form solution ``kkt``.
    v_target : ndarray (3,)
        Prescribed racket-head velocity at impact, m/s.
    free : ndarray (n_joints,) bool
        Optimised joints.
    kkt : KKTSolution
        Closed-form solution (residual, multipliers, cond).
    osqp : KKTSolution or None
        cvxpy/OSQP solution of the same problem (None when planned without the cross-check).
    agreement : float or None
        ``|x_osqp - x_kkt| / |x_kkt|`` (1); None without the cross-check.
    extrapolation : float
        :func:`evaluate` accepts ``t`` in ``[-extrapolation, T + extrapolation]``, s.
    """

    T: float
    q_I: np.ndarray
    q_F: np.ndarray
    v_target: np.ndarray
    free: np.ndarray
    kkt: KKTSolution
    osqp: KKTSolution | None
    agreement: float | None
    extrapolation: float

    @property
    def c1(self) -> np.ndarray:
        """Linear coefficients (12,), rad (``kkt.c1``)."""
        return self.kkt.c1

    @property
    def c2(self) -> np.ndarray:
        """Quadratic coefficients (12,), rad (``kkt.c2``)."""
        return self.kkt.c2

    @property
    def c3(self) -> np.ndarray:
        """Cubic coefficients (12,), rad (``kkt.c3 = Delta theta - c1 - c2``)."""
        return self.kkt.c3


def _delta(q_initial, q_final, free):
    n = np.asarray(free).size
    qI = check_q(q_initial, "q_initial", n)
    qF = check_q(q_final, "q_final", n)
    if qI.shape != (n,) or qF.shape != (n,):
        raise InputError(f"q_initial and q_final must have shape ({n},), got {qI.shape}, {qF.shape}")
    d = qF - qI
    moved = ~free & (np.abs(d) > FROZEN_ATOL)
    if moved.any():
        js = (np.flatnonzero(moved) + 1).tolist()
        raise InputError(f"q_final must equal q_initial on the frozen (grip) joints theta{js}: "
                         f"final {np.rad2deg(qF[moved]).round(6).tolist()} deg vs initial "
                         f"{np.rad2deg(qI[moved]).round(6).tolist()} deg")
    return qI, qF, d


def plan_swing(model: ChainModel, q_initial, q_final, v_target, T, params: TrajectoryParams, *,
               cross_check: bool = True) -> Trajectory:
    """Plan the swing theta^I -> theta^F in time ``T`` (s) reaching ``v_target`` (m/s) at impact.

    ``J = head_jacobian`` at ``q_final`` (analytic, Eq. 11); the QP is solved in closed form
    (:func:`solve_kkt`) and, with ``cross_check`` (default), with OSQP (:func:`solve_kkt_osqp`,
    about half a second with cvxpy's import); a relative disagreement above
    :data:`AGREEMENT_RTOL` raises :class:`SolverError`. Angles in rad.
    """
    qI, qF, d = _delta(q_initial, q_final, params.free)
    J = head_jacobian(model, forward_kinematics(model, qF))
    kkt = solve_kkt(J, d, v_target, T, free=params.free)
    if not cross_check:
        return Trajectory(float(T), qI, qF, as_finite_array("v_target", v_target, shape=(3,)), params.free.copy(),
                          kkt, None, None, params.extrapolation)
    osqp = solve_kkt_osqp(J, d, v_target, T, free=params.free, params=params)
    agree = relative_difference(osqp, kkt)
    if agree > AGREEMENT_RTOL:
        raise SolverError(f"closed form and OSQP disagree: relative difference {agree:.3e} > {AGREEMENT_RTOL:g}")
    return Trajectory(float(T), qI, qF, as_finite_array("v_target", v_target, shape=(3,)), params.free.copy(),
                      kkt, osqp, agree, params.extrapolation)


def check_times(t, T: float, extrapolation: float) -> np.ndarray:
    """``t`` (s, scalar or 1-D) as a 1-D float array inside ``[-extrapolation, T + extrapolation]``
    (the swing ``[0, T]`` plus the evaluation margin), or :class:`InputError` naming the range."""
    t = np.atleast_1d(as_finite_array("t", t))
    if t.ndim != 1:
        raise InputError(f"t must be a scalar or 1-D array of times in s, got shape {t.shape}")
    lo, hi = -extrapolation, T + extrapolation
    if t.size and (t.min() < lo or t.max() > hi):
        raise InputError(f"t must lie in [{lo:g}, {hi:g}] s (the swing [0, T] plus the evaluation "
                         f"margin), got [{t.min():g}, {t.max():g}] s")
    return t


def evaluate(traj: Trajectory, t):
    """Joint angles, rates and accelerations of the cubic at times ``t`` (s), analytically.

    ``t`` (scalar or 1-D) may lie in ``[-traj.extrapolation, T + traj.extrapolation]`` (the
    polynomial itself, so central differences at the ends are exact in the model). Returns
    ``(q, qd, qdd)`` in rad, rad/s, rad/s^2, each of shape ``(len(t), 12)``.
    """
    t = check_times(t, traj.T, traj.extrapolation)
    return cubic_values(traj.q_I, traj.c1, traj.c2, traj.c3, traj.T, t / traj.T)


def cubic_values(q_initial, c1, c2, c3, T, s):
    """Angles, rates, accelerations of the cubic of Eq. 22 at normalised times ``s = t / T``, for
    swings on leading axes (no validation: :func:`evaluate` and :func:`evaluate_cubic` check).

    ``q_initial``, ``c1..c3``: (..., n_joints) rad; ``T``: float or (...) s; ``s``: (M,). Returns
    ``(q, qd, qdd)`` in rad, rad/s, rad/s^2, each (..., M, n_joints): ``q = q_I + c1 s + c2 s^2 +
    c3 s^3``, ``qd = (c1 + 2 c2 s + 3 c3 s^2) / T``, ``qdd = (2 c2 + 6 c3 s) / T^2`` (Eq. 23).
    """
    S = np.asarray(s, dtype=float)[:, None]
    Tn = np.asarray(T, dtype=float)[..., None, None]
    qI, a1, a2, a3 = (np.asarray(x, dtype=float)[..., None, :] for x in (q_initial, c1, c2, c3))
    return (qI + a1 * S + a2 * S**2 + a3 * S**3, (a1 + 2.0 * a2 * S + 3.0 * a3 * S**2) / Tn,
            (2.0 * a2 + 6.0 * a3 * S) / Tn**2)


def peak_joint_speeds(traj: Trajectory) -> np.ndarray:
    """``max_{t in [0, T]} |dtheta_i/dt|`` per joint (12,), rad/s, exactly.

    ``dtheta/dt`` is quadratic in ``s``; its extremes are at ``s = 0``, ``s = 1`` and the vertex
    ``s = -c2/(3 c3)`` when inside ``[0, 1]``.
    """
    with np.errstate(divide="ignore", invalid="ignore"):
        sv = np.where(traj.c3 != 0.0, -traj.c2 / (3.0 * traj.c3), 0.0)
    sv = np.clip(sv, 0.0, 1.0)

    def rate(s):
        return np.abs(traj.c1 + 2.0 * traj.c2 * s + 3.0 * traj.c3 * s**2) / traj.T

    return np.max(np.stack([rate(0.0), rate(1.0), rate(sv)]), axis=0)


@dataclass(frozen=True)
class PhysiologyRow:
    """Peak model joint speed against a measured peak (Fleisig et al. 2003)."""

    name: str
    joints: tuple
    peak: float        #: model peak over the mapped joints, rad/s
    peak_joint: int    #: the joint (paper number) that reaches it
    reference: float   #: measured peak, rad/s
    exceeds: bool


def physiology_check(traj: Trajectory, params: TrajectoryParams) -> tuple:
    """Compare :func:`peak_joint_speeds` with ``params.physiology`` (rad/s); one row per reference."""
    peaks = peak_joint_speeds(traj)
    rows = []
    for name, (ref, joints) in (params.physiology or {}).items():
        idx = np.asarray(joints) - 1
        k = int(np.argmax(peaks[idx]))
        rows.append(PhysiologyRow(name, tuple(joints), float(peaks[idx][k]), int(joints[k]), float(ref),
                                  bool(peaks[idx][k] > ref)))
    return tuple(rows)


# --------------------------------------------------------------------------------------------
# Swing duration
# --------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class TSweep:
    """The fixed-T problem solved over a grid of ``T`` (Sec. 4.3: residual 'essentially flat').

    Attributes (all ``(nT,)``)
    ----------------------------
    T : swing durations, s.
    residual : ``|J dq/dt(T) - v_target|``, m/s.
    objective : ``|c1|^2 + |c2|^2``, rad^2.
    effort : kinetic effort ``E = int_0^T |dq/dt|^2 dt``, rad^2/s.
    cond : condition numbers of the KKT matrices.
    """

    T: np.ndarray
    residual: np.ndarray
    objective: np.ndarray
    effort: np.ndarray
    cond: np.ndarray


#: 3-point Gauss-Legendre rule on [0, 1]: exact for |dq/ds|^2, a polynomial of degree 4.
_GL_X, _GL_W = np.polynomial.legendre.leggauss(3)
_GL_S, _GL_W = 0.5 * (_GL_X + 1.0), 0.5 * _GL_W


def _effort(c1, c2, c3, T):
    """``int_0^T |dq/dt|^2 dt = (1/T) int_0^1 |dq/ds|^2 ds`` (rad^2/s), batched over leading axes."""
    s = _GL_S[:, None]
    dq_ds = c1[..., None, :] + 2.0 * c2[..., None, :] * s + 3.0 * c3[..., None, :] * s**2
    return np.einsum("k,...k->...", _GL_W, np.sum(dq_ds**2, axis=-1)) / T


def _sweep_arrays(model, q_I, q_F, v_target, T_grid, free):
    _, qF, d = _delta(q_I, q_F, free)
    J = head_jacobian(model, forward_kinematics(model, qF))
    T = as_finite_array("T_grid", T_grid)
    if T.ndim != 1 or T.size < 1 or np.any(T <= 0):
        raise InputError(f"T_grid must be a non-empty 1-D array of durations > 0 s, got {T}")
    _, d, v, _, free = _check_problem(J, d, v_target, float(T[0]), free)
    c1, c2, c3, _, x, K = kkt_coefficients(J, d, v, T, free)
    return T, J, v, K, x, c1, c2, c3


def sweep_T(model: ChainModel, q_I, q_F, v_target, T_grid, free=None) -> TSweep:
    """Solve the KKT system for every ``T`` in ``T_grid`` (s), vectorised; see :class:`TSweep`."""
    free = _default_free(free, model.n_joints)
    T, J, v, K, x, c1, c2, c3 = _sweep_arrays(model, q_I, q_F, v_target, T_grid, free)
    return TSweep(T, _impact_residual(J, c1, c2, c3, v, T), np.sum(x**2, axis=-1),
                  _effort(c1, c2, c3, T), np.linalg.cond(K))


def _default_free(free, n: int = N_JOINTS):
    """``free`` as a boolean mask (n,); ``None``: all ``n`` joints but :data:`DEFAULT_FROZEN` (the
    paper's chain; another chain passes its own mask, :attr:`TrajectoryParams.free`)."""
    if free is None:
        if n != N_JOINTS:
            raise InputError(f"free must be given for a chain of {n} joints (the default freezes the paper's "
                             f"theta{list(DEFAULT_FROZEN)} of {N_JOINTS})")
        free = np.ones(N_JOINTS, dtype=bool)
        free[np.array(DEFAULT_FROZEN) - 1] = False
    return np.asarray(free, dtype=bool)


@dataclass(frozen=True)
class SwingTime:
    """Result of :func:`choose_T`.

    Attributes
    ----------
    T : float
        Chosen duration, s, in ``[T_min, T_max]``.
    T_unconstrained : float
        Minimiser of the rule's criterion over ``T > 0``, s (``inf`` if none).
    at_bound : bool
        ``T`` was clipped to the interval.
    rule : str
        The rule applied.
    effort : float
        Criterion at ``T`` (kinetic effort, rad^2/s).
    effort_coefficients : ndarray (3,)
        ``(Q0, Q1, Q2)`` with ``E(T) = Q0/T + Q1 + Q2 T``.
    """

    T: float
    T_unconstrained: float
    at_bound: bool
    rule: str
    effort: float
    effort_coefficients: np.ndarray


def _quadratic_through(x, y):
    """``(a0, a1, a2)`` of the parabola ``a0 + a1 x + a2 x^2`` through three points, by Newton's
    divided differences in float arithmetic (exact interpolation; no least-squares solve whose
    last bits depend on the BLAS kernel, as ``np.polyfit``'s do)."""
    x0, x1, x2 = (float(v) for v in x)
    y0, y1, y2 = (float(v) for v in y)
    d01 = (y1 - y0) / (x1 - x0)
    d12 = (y2 - y1) / (x2 - x1)
    a2 = (d12 - d01) / (x2 - x0)
    a1 = d01 - a2 * (x0 + x1)
    return y0 - x0 * (a1 + a2 * x0), a1, a2


def choose_T(model: ChainModel, q_I, q_F, v_target, params: TrajectoryParams) -> SwingTime:
    """The swing duration by the rule of ``data/trajectory.toml`` (``min_kinetic_effort``).

    The KKT solution is affine in ``T`` (module docstring), hence so are the coefficients and
    ``dq/ds``; ``Q(T) = int_0^1 |dq/ds|^2 ds`` is quadratic in ``T`` and the kinetic effort
    ``E(T) = int_0^T |dq/dt|^2 dt = Q(T)/T = Q0/T + Q1 + Q2 T`` is minimal at ``T* = sqrt(Q0/Q2)``.
    ``Q`` is recovered exactly from three KKT solves; ``T*`` is clipped to ``[T_min, T_max]``.
    """
    free = params.free
    Ts = np.array([params.T_min, 0.5 * (params.T_min + params.T_max), params.T_max])
    if params.T_max == params.T_min:
        Ts = params.T_min * np.array([0.5, 1.0, 1.5])
    _, _, _, _, _, c1, c2, c3 = _sweep_arrays(model, q_I, q_F, v_target, Ts, free)
    Q = _effort(c1, c2, c3, Ts) * Ts
    Q0, Q1, Q2 = _quadratic_through(Ts, Q)
    T_star = float(np.sqrt(Q0 / Q2)) if (Q2 > 0 and Q0 > 0) else (float("inf") if Q0 > 0 else 0.0)
    T = float(np.clip(T_star, params.T_min, params.T_max))
    return SwingTime(T, T_star, bool(T != T_star), params.rule, float(Q0 / T + Q1 + Q2 * T),
                     np.array([Q0, Q1, Q2]))


# --------------------------------------------------------------------------------------------
# Samples for artifacts
# --------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Snapshots:
    """The swing at normalised times ``s`` (for the 3-D sequence figures).

    Attributes
    ----------
    s : ndarray (k,)
        Normalised times.
    q : ndarray (k, 12)
        Joint angles, rad.
    state : ChainState
        Forward kinematics batched over ``k``.
    v_head : ndarray (k, 3)
        Racket-head velocity ``J(q) dq/dt``, m/s.
    """

    s: np.ndarray
    q: np.ndarray
    state: object
    v_head: np.ndarray


def snapshots(model: ChainModel, traj: Trajectory, s) -> Snapshots:
    """Postures, FK states and racket-head velocities of ``traj`` at normalised times ``s``."""
    s = np.atleast_1d(as_finite_array("s", s))
    q, qd, _ = evaluate(traj, s * traj.T)
    st = forward_kinematics(model, q)
    v = np.einsum("kij,kj->ki", head_jacobian(model, st), qd)
    return Snapshots(s, q, st, v)


# --------------------------------------------------------------------------------------------
# Other cubics on the same boundary conditions
# --------------------------------------------------------------------------------------------
#: Names of :func:`alternative_cubics`, in the order they are returned.
ALTERNATIVE_CUBICS = ("from_rest", "zero_end_acceleration", "minimum_acceleration")


def impact_rates(J, v_target, free=None, metric=None) -> np.ndarray:
    """Joint rates at impact of least ``qd . W qd`` that give ``J qd = v_target`` (rad/s, (12,)).

    ``qd_f = W^-1 J_f^T (J_f W^-1 J_f^T)^-1 v_target`` on the free joints, zero on the frozen
    ones; ``W = I`` (``metric=None``) is the minimum-norm solution ``J_f^+ v_target``, ``W = M(q^F)``
    (:func:`servelib.dynamics.mass_matrix`) the least kinetic energy at impact.

    Parameters
    ----------
    J : array_like (3, 12)
        Racket-head Jacobian at the impact posture, m/rad (Eq. 11).
    v_target : array_like (3,)
        Racket-head velocity at impact, m/s (Eq. 25).
    free : array_like (n_joints,) of bool, optional
        Optimised joints (default: all but theta11, theta12).
    metric : array_like (12, 12), optional
        Symmetric positive-definite weight ``W`` on the joint rates; its free-joint block is used.
    """
    J = as_finite_array("J", J)
    n = J.shape[-1] if J.ndim == 2 else N_JOINTS
    J = as_finite_array("J", J, shape=(3, n))
    free = _default_free(free, n)
    v = as_finite_array("v_target", v_target, shape=(3,))
    Jf = J[:, free]
    if metric is None:
        Wi = np.eye(int(free.sum()))
    else:
        W = as_finite_array("metric", metric, shape=(n, n))[np.ix_(free, free)]
        if not np.allclose(W, W.T, rtol=1e-10, atol=0.0) or np.linalg.eigvalsh(0.5 * (W + W.T))[0] <= 0:
            raise InputError("metric must be symmetric positive definite on the free joints")
        Wi = np.linalg.inv(0.5 * (W + W.T))
    sv = np.linalg.svd(Jf, compute_uv=False)
    if sv[-1] <= RANK_RTOL * sv[0]:
        raise InputError(f"J on the free joints must have rank 3 (singular values {sv})")
    out = np.zeros(n)
    out[free] = Wi @ Jf.T @ np.linalg.solve(Jf @ Wi @ Jf.T, v)
    return out


def alternative_cubics(J, delta_theta, v_target, T, free=None, rate_metric=None) -> dict:
    """Other cubics (Eq. 22) on the paper's boundary conditions (Eqs. 24, 25), for comparison.

    Every cubic returned starts at ``theta^I``, ends at ``theta^I + delta_theta`` (Eq. 24) and
    reaches ``J qd(T) = v_target`` (Eq. 25); only the rule fixing the remaining freedom differs
    from Sec. 4.3's ``min |c1|^2 + |c2|^2`` (:func:`solve_kkt`). With ``d = delta_theta`` and
    ``r = qd(T)`` per free joint:

    * ``"from_rest"``: ``qd(0) = 0`` (``c1 = 0``) and ``r`` = :func:`impact_rates`; then
      ``c3 = T r - 2 d``, ``c2 = d - c3``;
    * ``"zero_end_acceleration"``: ``qdd(T) = 0`` (``c2 = -3 c3``) and ``r`` = :func:`impact_rates`;
      then ``c3 = d - T r``, ``c1 = d + 2 c3``;
    * ``"minimum_acceleration"``: ``min sum_i int_0^1 (d^2 theta_i/ds^2)^2 ds`` subject to
      Eqs. 24, 25 (the rates at impact are free): per joint ``int_0^1 (2 c2 + 6 c3 s)^2 ds =
      4 c2^2 + 12 c2 c3 + 12 c3^2``, a linear KKT system in ``x = [c1; c2]`` with
      ``c3 = d - c1 - c2`` (its multipliers are not returned).

    Parameters
    ----------
    J : array_like (3, 12)
        Racket-head Jacobian at ``theta^F``, m/rad.
    delta_theta : array_like (n_joints,)
        ``theta^F - theta^I``, rad (zero on frozen joints).
    v_target : array_like (3,)
        Racket-head velocity at impact, m/s.
    T : float
        Swing duration, s.
    free : array_like (n_joints,) of bool, optional
        Optimised joints (default: all but theta11, theta12).
    rate_metric : array_like (12, 12), optional
        Weight of :func:`impact_rates` for the first two cubics (default identity).

    Returns
    -------
    dict
        ``name -> (c1, c2, c3)`` for the names of :data:`ALTERNATIVE_CUBICS`, each ``(12,)`` in rad,
        zero on frozen joints. Evaluate them with :func:`evaluate_cubic`.
    """
    free = _default_free(free, np.asarray(delta_theta).size)
    Jf, d_all, v, T, free = _check_problem(J, delta_theta, v_target, T, free)
    d = d_all[free]
    n = d.size
    r = impact_rates(J, v, free, rate_metric)[free]
    out = {}
    c3 = T * r - 2.0 * d
    out["from_rest"] = (np.zeros(n), d - c3, c3)
    c3 = d - T * r
    out["zero_end_acceleration"] = (d + 2.0 * c3, -3.0 * c3, c3)
    # minimum acceleration: c2 = S x, c3 = d + E x; cost (c2, c3) -> 4 c2^2 + 12 c2 c3 + 12 c3^2
    E = -np.hstack([np.eye(n), np.eye(n)])
    S = np.hstack([np.zeros((n, n)), np.eye(n)])
    H = 4.0 * S.T @ S + 6.0 * (S.T @ E + E.T @ S) + 12.0 * E.T @ E
    g = -(6.0 * S.T @ d + 12.0 * E.T @ d)                  # cost = x'Hx - 2 g'x + const
    A, b, _ = kkt_system(Jf, d, v, T)
    K = np.block([[2.0 * H, A.T], [A, np.zeros((3, 3))]])
    x = np.linalg.solve(K, np.concatenate([2.0 * g, b]))[:2 * n]
    out["minimum_acceleration"] = (x[:n], x[n:], d - x[:n] - x[n:])
    full = {}
    for name in ALTERNATIVE_CUBICS:
        cs = []
        for c in out[name]:
            z = np.zeros(free.size)
            z[free] = c
            cs.append(z)
        full[name] = tuple(cs)
    return full


def evaluate_cubic(q_initial, c1, c2, c3, T, t):
    """Angles, rates, accelerations of the cubic of Eq. 22 at times ``t`` (s); scaling of Eq. 23.

    ``q = q_I + c1 s + c2 s^2 + c3 s^3``, ``qd = (c1 + 2 c2 s + 3 c3 s^2) / T``,
    ``qdd = (2 c2 + 6 c3 s) / T^2`` with ``s = t / T``. ``q_initial``, ``c1..c3``: (12,) rad;
    ``t``: scalar or 1-D. Returns ``(q, qd, qdd)`` in rad, rad/s, rad/s^2, each ``(len(t), 12)``.
    """
    qI = as_finite_array("q_initial", q_initial)
    if qI.ndim != 1:
        raise InputError(f"q_initial must have shape (n_joints,) (rad), got {qI.shape}")
    cs = [as_finite_array(nm, c, shape=qI.shape[-1:]) for nm, c in (("c1", c1), ("c2", c2), ("c3", c3))]
    T = check_range("T", T, 0.0, None, "s", lo_open=True)
    t = np.atleast_1d(as_finite_array("t", t))
    if t.ndim != 1:
        raise InputError(f"t must be a scalar or 1-D array of times in s, got shape {t.shape}")
    return cubic_values(qI, *cs, T, t / T)


def acceleration_cost(c2, c3) -> float:
    """``sum_i int_0^1 (d^2 theta_i / ds^2)^2 ds = sum_i 4 c2_i^2 + 12 c2_i c3_i + 12 c3_i^2`` (rad^2),
    the criterion of the ``"minimum_acceleration"`` cubic of :func:`alternative_cubics`."""
    c2 = as_finite_array("c2", c2)
    c3 = as_finite_array("c3", c3, shape=c2.shape)
    return float(np.sum(4.0 * c2**2 + 12.0 * c2 * c3 + 12.0 * c3**2))
