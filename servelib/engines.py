"""Other rigid-body engines on servelib's chain, as independent references: Pinocchio, MuJoCo, OpenSim.

Every helper takes and returns joint arrays in joint-number order ``(N, n_joints)`` (the paper's
``(N, 12)`` on ``paper12``; rad, rad/s, rad/s^2, N m); generalized forces are along ``+theta_i``,
as in :mod:`servelib.dynamics` (``tau . qd`` is
the power delivered to the chain), so results compare directly with
:func:`servelib.dynamics.inverse_dynamics`. The engines are imported when a helper runs, so this
module imports without them (they are test dependencies: ``python -m pip install -e ".[dev]"``).

* Pinocchio (``pin`` 4.1): :func:`pinocchio_inverse_dynamics` builds a model from the URDF string of
  :func:`servelib.urdf.chain_to_urdf` (the revolute joints of the chain, 12 on the paper's, and
  its bodies, Sec. 5.1), sets its gravity to ``body.g`` and calls the recursive Newton-Euler algorithm ``rnea``
  (Featherstone 2008, *Rigid Body Dynamics Algorithms*, Springer, ch. 5) once per sample; its joint
  coordinates equal the paper's angles (sign +1, offset 0).
* MuJoCo (``mujoco`` 4.x): the MJCF of :mod:`servelib.mjcf`, converted through its joint mapping
  (:func:`servelib.mjcf.joint_mapping`: ``qpos[address] = sign * theta + offset``).
* OpenSim (``opensim`` 4.6): the model of :mod:`servelib.opensim_export`, whose coordinates
  ``theta_<n>`` (``joint_<n>`` on another chain) are found in the mobility vector by setting one
  speed at a time.
"""

import numpy as np

from servelib.errors import InputError, as_finite_array
from servelib.kinematics import N_JOINTS


#: Pinocchio models already built, keyed by (id(model), id(body)) with the objects kept alive.
_PIN_CACHE: dict = {}


def _import_pinocchio():
    try:
        import pinocchio
    except ImportError as exc:  # a clear message instead of a bare ModuleNotFoundError
        raise ImportError("servelib.engines needs Pinocchio for pinocchio_inverse_dynamics: install it with "
                          "`python -m pip install \"pin==4.1.*\"` (package 'pin', module 'pinocchio')") from exc
    return pinocchio


def pinocchio_model(model, body):
    """Pinocchio ``(Model, Data, idx)`` of the chain: ``idx[n - 1]`` is the Pinocchio coordinate of
    joint ``n`` (the paper's on ``paper12``). Built from :func:`servelib.urdf.chain_to_urdf` with gravity ``body.g``
    (m/s^2); cached per ``(model, body)`` object pair."""
    from servelib.dynamics import BodyParams
    from servelib.kinematics import ChainModel
    from servelib.urdf import chain_to_urdf, joint_name

    if not isinstance(model, ChainModel):
        raise InputError(f"model must be a servelib.kinematics.ChainModel, got {type(model).__name__}")
    if not isinstance(body, BodyParams):
        raise InputError(f"body must be a servelib.dynamics.BodyParams, got {type(body).__name__}")
    key = (id(model), id(body))
    hit = _PIN_CACHE.get(key)
    if hit is not None and hit[0] is model and hit[1] is body:
        return hit[2]
    pin = _import_pinocchio()
    pm = pin.buildModelFromXML(chain_to_urdf(model, body))
    pm.gravity.linear = np.asarray(body.g, dtype=float)
    idx = np.array([pm.idx_qs[pm.getJointId(joint_name(n, model))] for n in range(1, model.n_joints + 1)])
    out = (pm, pm.createData(), idx)
    _PIN_CACHE[key] = (model, body, out)
    return out


def pinocchio_inverse_dynamics(model, body, q, qd, qdd):
    """Joint torques of the chain by Pinocchio's ``rnea``: total and gravitational part.

    Parameters
    ----------
    model : servelib.kinematics.ChainModel
        The chain (the 12-DOF chain of Sec. 2 or another of ``data/chains/``).
    body : servelib.dynamics.BodyParams
        Masses, centres of mass, inertias of the chain's bodies and gravity ``g`` (Sec. 5.1).
    q, qd, qdd : array_like (N, n_joints) or (n_joints,)
        Joint angles (rad), rates (rad/s) and accelerations (rad/s^2), joint-number order.

    Returns
    -------
    tau, tau_g : ndarray (N, n_joints)
        ``tau = rnea(q, qd, qdd)`` and ``tau_g = rnea(q, 0, 0)`` in N m, the paper's order: the
        total torque and its gravitational part (Eq. 31, Sec. 5.3); the inertial part (Eq. 30) is
        ``tau - tau_g``. Sign: the generalized force the actuator at joint ``i`` exerts along its
        axis ``+n_i``.

    Raises
    ------
    InputError
        Arrays of the wrong shape or non-finite values; ``model``/``body`` of the wrong type.
    ImportError
        Pinocchio is not installed (the message says how to install it).
    """
    nj = getattr(model, "n_joints", N_JOINTS)
    arrs = []
    for name, x in (("q", q), ("qd", qd), ("qdd", qdd)):
        a = as_finite_array(name, x)
        a = a[None, :] if a.ndim == 1 else a
        if a.ndim != 2 or a.shape[-1] != nj:
            raise InputError(f"{name} must have shape (N, {nj}) or ({nj},) (joint-number order), got {a.shape}")
        arrs.append(a)
    q, qd, qdd = arrs
    if not q.shape == qd.shape == qdd.shape:
        raise InputError(f"q, qd and qdd must have the same shape, got {q.shape}, {qd.shape}, {qdd.shape}")
    pin = _import_pinocchio()
    pm, pdata, idx = pinocchio_model(model, body)
    order = np.argsort(idx)                      # pinocchio coordinate -> paper column
    qp, vp, ap = (np.ascontiguousarray(x[:, order]) for x in (q, qd, qdd))
    zero = np.zeros(pm.nv)
    tau, tau_g = np.empty_like(q), np.empty_like(q)
    for i in range(q.shape[0]):
        tau[i] = pin.rnea(pm, pdata, qp[i], vp[i], ap[i])[idx]
        tau_g[i] = pin.rnea(pm, pdata, qp[i], zero, zero)[idx]
    return tau, tau_g


def _mj_os_rows(name, x, nj=N_JOINTS):
    x = np.atleast_2d(np.asarray(x, dtype=float))
    if x.ndim != 2 or x.shape[-1] != nj or not np.all(np.isfinite(x)):
        raise InputError(f"{name} must be finite joint rows of shape (N, {nj}), got {x.shape}")
    return x


def mujoco_chain(model, body):
    """``(mj_model, mj_data, index)`` for a servelib chain and its bodies, through
    :func:`servelib.mjcf.chain_to_mjcf`; ``index = (address, sign, offset)`` arrays (n_joints,) in
    joint-number order (the mapping of :func:`servelib.mjcf.joint_mapping`)."""
    import mujoco

    from servelib import mjcf

    m = mujoco.MjModel.from_xml_string(mjcf.chain_to_mjcf(model, body))
    j = mjcf.joint_mapping(model)["joints"]
    index = (np.array([x["address"] for x in j]), np.array([x["sign"] for x in j], float),
             np.array([x["offset"] for x in j], float))
    return m, mujoco.MjData(m), index


def _mj_set(d, index, q, qd=None, qdd=None):
    a, sign, off = index
    d.qpos[a] = sign * q + off
    if qd is not None:
        d.qvel[a] = sign * qd
    if qdd is not None:
        d.qacc[a] = sign * qdd


def mujoco_inverse(chain, q, qd, qdd) -> np.ndarray:
    """``mj_inverse`` (``qfrc_inverse = M qacc + bias - passive``) at rows ``q, qd, qdd``
    (N, 12), paper order; returns (N, 12) N m, paper order. ``chain``: :func:`mujoco_chain`."""
    import mujoco

    m, d, index = chain
    nj = len(index[0])
    q, qd, qdd = _mj_os_rows("q", q, nj), _mj_os_rows("qd", qd, nj), _mj_os_rows("qdd", qdd, nj)
    a, sign, _ = index
    out = np.empty_like(q)
    for i in range(len(q)):
        _mj_set(d, index, q[i], qd[i], qdd[i])
        mujoco.mj_inverse(m, d)
        out[i] = sign * d.qfrc_inverse[a]
    return out


def mujoco_gravity(chain, q) -> np.ndarray:
    """MuJoCo's bias force at rest (``qfrc_bias`` with ``qvel = 0``: gravity alone), (N, 12) N m,
    paper order, at rows ``q`` (N, 12)."""
    import mujoco

    m, d, index = chain
    nj = len(index[0])
    q = _mj_os_rows("q", q, nj)
    a, sign, _ = index
    out = np.empty_like(q)
    for i in range(len(q)):
        _mj_set(d, index, q[i], np.zeros(nj))
        mujoco.mj_forward(m, d)
        out[i] = sign * d.qfrc_bias[a]
    return out


def mujoco_forward_acceleration(chain, q, qd, tau) -> np.ndarray:
    """``qacc`` of ``mj_forward`` with ``qfrc_applied = tau`` at rows ``q, qd, tau`` (N, 12),
    paper order; returns (N, 12) rad/s^2, paper order (MuJoCo's ``M^-1 (tau - bias)``)."""
    import mujoco

    m, d, index = chain
    nj = len(index[0])
    q, qd, tau = _mj_os_rows("q", q, nj), _mj_os_rows("qd", qd, nj), _mj_os_rows("tau", tau, nj)
    a, sign, _ = index
    out = np.empty_like(q)
    for i in range(len(q)):
        _mj_set(d, index, q[i], qd[i])
        d.qfrc_applied[:] = 0.0
        d.qfrc_applied[a] = sign * tau[i]
        mujoco.mj_forward(m, d)
        out[i] = sign * d.qacc[a]
    return out


def _os_names(model) -> list:
    """The coordinate names of an ``.osim`` model of :mod:`servelib.opensim_export` in joint-number
    order: ``theta_1..`` (the paper's chain) or ``joint_1..`` (another chain)."""
    cs = model.getCoordinateSet()
    have = {cs.get(k).getName() for k in range(cs.getSize())}
    prefix = "theta" if "theta_1" in have else "joint"
    return [f"{prefix}_{n}" for n in range(1, len(have) + 1)]


def opensim_chain(path):
    """``(model, state, order)`` for an ``.osim`` file written by :mod:`servelib.opensim_export`:
    the loaded, initialised model, its default state and, per joint (joint-number order), the
    index of its coordinate's speed in the mobility vector ``u`` (n_joints,)."""
    import opensim

    model = opensim.Model(str(path))
    state = model.initSystem()
    cs = model.getCoordinateSet()
    names = _os_names(model)
    order = np.empty(len(names), int)
    for i, nm in enumerate(names):
        state.updU().setToZero()
        if not cs.contains(nm):
            raise InputError(f"{path}: has no coordinate {nm}")
        cs.get(nm).setSpeedValue(state, 1.0)
        u = np.array([state.getU().get(k) for k in range(state.getNU())])
        if np.count_nonzero(u) != 1:
            raise InputError(f"{path}: coordinate {nm} does not own exactly one mobility")
        order[i] = int(np.argmax(u))
    state.updU().setToZero()
    return model, state, order


def _os_set(chain, q, qd):
    model, state, order = chain
    cs = model.getCoordinateSet()
    for i, nm in enumerate(_os_names(model)):
        c = cs.get(nm)
        c.setValue(state, float(q[i]), False)
        c.setSpeedValue(state, float(qd[i]))
    model.realizeVelocity(state)


def opensim_inverse_dynamics(chain, q, qd, qdd) -> np.ndarray:
    """OpenSim's ``InverseDynamicsSolver`` at the exact rows ``q, qd, qdd`` (N, 12), paper order
    (no filtering, no external loads): generalized forces (N, 12), N m, paper order."""
    import opensim

    model, state, order = chain
    nj = len(order)
    q, qd, qdd = _mj_os_rows("q", q, nj), _mj_os_rows("qd", qd, nj), _mj_os_rows("qdd", qdd, nj)
    solver = opensim.InverseDynamicsSolver(model)
    out = np.empty_like(q)
    for i in range(len(q)):
        _os_set(chain, q[i], qd[i])
        udot = opensim.Vector(state.getNU(), 0.0)
        for j, k in enumerate(order):
            udot.set(int(k), float(qdd[i, j]))
        f = solver.solve(state, udot)
        out[i] = [f.get(int(k)) for k in order]
    return out


def opensim_marker(chain, name, q) -> np.ndarray:
    """Ground positions (N, 3), m, of the model's marker ``name`` at rows ``q`` (N, 12)."""
    model, state, order = chain
    q = _mj_os_rows("q", q, len(order))
    marker = model.getMarkerSet().get(name)
    out = np.empty((len(q), 3))
    for i in range(len(q)):
        _os_set(chain, q[i], np.zeros(len(order)))
        p = marker.getLocationInGround(state)
        out[i] = [p.get(k) for k in range(3)]
    return out


def opensim_body_pose(chain, name, q):
    """Rotations (N, 3, 3) body -> ground and origins (N, 3), m, of body ``name`` at rows ``q``."""
    model, state, order = chain
    q = _mj_os_rows("q", q, len(order))
    body = model.getBodySet().get(name)
    R, o = np.empty((len(q), 3, 3)), np.empty((len(q), 3))
    for i in range(len(q)):
        _os_set(chain, q[i], np.zeros(len(order)))
        X = body.getTransformInGround(state)
        R[i] = [[X.R().get(a, b) for b in range(3)] for a in range(3)]
        o[i] = [X.p().get(a) for a in range(3)]
    return R, o
