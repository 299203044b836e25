"""One serve for OpenSim (``servelib export opensim DIR --serve S --mode M``): model, motion, forces.

Three files in ``DIR`` (``<stem> = serve_<serve>_<mode>``):

* ``<stem>.osim``: the 12-DOF chain of Sec. 2 (or any chain of ``data/chains/``, :func:`chain_to_osim`)
  with the bodies of Sec. 5 as an OpenSim 4 model.
  The joints leading to each body are one or two ``CustomJoint`` s (:func:`joint_runs`) whose
  ``rotation1..3`` are the servelib joints in chain order, each a ``Coordinate`` ``theta_<n>``
  equal to the paper's angle (rad; ``joint_<n>`` on another chain) through ``LinearFunction`` ``1 phi``: OpenSim composes them as
  a body-fixed sequence, ``R_child = R_parent R_offset Rot(a_1, q_1 + phi_1) Rot(a_2, ...) ...``,
  which is the serial form ``R_child = R_parent R0 Rot(axis, theta)`` of
  :mod:`servelib.kinematics` (``phi = 0`` except the elbow, whose pre-rotation
  ``Rot(hinge, -elbow_straight)`` is about its own axis; a first joint's pre-rotation and offset
  ``p0`` are the parent offset frame, written as OpenSim's frame-fixed x-y-z angles
  ``R = Rx(a) Ry(b) Rz(c)``). Bodies: the five of :data:`servelib.kinematics.BODIES` with mass,
  centre of mass (body frame) and inertia about the centre of mass in the body frame,
  ``Ixx Iyy Izz Ixy Ixz Iyz`` (OpenSim's order); OpenSim refuses collinear axes in one joint
  (the arm's theta_6 and theta_8 are both about the arm's line), so theta_6 ends at a massless
  body ``link_after_theta_6`` (Simbody accepts one massless body between massive ones, not two).
  The root joint's parent frame is ``ground`` offset to the serve's hip ``r_hip_B`` (the body
  frame of Sec. 2: origin on the ground below the hip, z up). Coordinate ranges: the joint limits
  of ``data/ik.toml`` for the chain's convention (rad), not clamped; default values: the swing's
  start ``q(0)``. Gravity ``body.g``. Markers at the chain points and at the racket-head
  centre ``racket_head`` (Eq. 10) (:func:`chain_markers`).
* ``<stem>.mot``: the swing ``q(t)`` at the pipeline's samples, OpenSim Storage format,
  ``inDegrees=yes``, columns ``time`` (s, from the start of the swing) and the coordinate names.
* ``<stem>.sto``: servelib's generalized forces ``tau`` (N m, exact virtual power, Sec. 5.2) at the
  same samples, columns ``time`` and ``theta_<n>_moment`` (the names OpenSim's inverse dynamics
  writes), ``inDegrees=no``.

Sign convention: ``theta_<n>_moment`` is the generalized force along ``+theta_<n>``, i.e.
servelib's ``tau`` (:mod:`servelib.dynamics`). The XML is written directly (no ``opensim``
package needed to export); the tests load it with ``opensim`` 4.6.
"""

from __future__ import annotations

import math
from pathlib import Path
from xml.sax.saxutils import escape

import numpy as np

from servelib.dynamics import BodyParams
from servelib.errors import InputError
from servelib.io import atomic_write_text
from servelib.kinematics import N_JOINTS, ChainModel, perp_basis, rodrigues
from servelib.urdf import chain_header, check_body, is_paper_chain, joint_name, serve_chain


def _f(x) -> str:
    return " ".join(repr(float(v)) for v in np.atleast_1d(x))


def xyz_body_fixed(R) -> np.ndarray:
    """Frame-fixed x-y-z angles ``(a, b, c)`` (rad) with ``R = Rx(a) Ry(b) Rz(c)`` (OpenSim's
    ``orientation`` of an offset frame)."""
    R = np.asarray(R, dtype=float)
    b = math.asin(max(-1.0, min(1.0, R[0, 2])))
    if math.hypot(R[0, 0], R[0, 1]) > 1e-9:
        a, c = math.atan2(-R[1, 2], R[2, 2]), math.atan2(-R[0, 1], R[0, 0])
    else:  # gimbal lock (b = +-90 deg): put everything in a
        a, c = math.atan2(R[2, 1], R[1, 1]), 0.0
    return np.array([a, b, c])


def _about_own_axis(R0, axis):
    """``phi`` with ``R0 = Rot(axis, phi)`` (rad), ``0`` for the identity, ``None`` otherwise."""
    if np.array_equal(R0, np.eye(3)):
        return 0.0
    a = np.asarray(axis, float)
    if not np.allclose(R0 @ a, a, atol=1e-12):
        return None
    e1, e2 = perp_basis(a)
    r = R0 @ e1
    phi = math.atan2(r @ e2, r @ e1)
    return phi if np.allclose(rodrigues(a, phi), R0, atol=1e-12) else None


def joint_runs(model: ChainModel) -> list:
    """How the chain becomes OpenSim ``CustomJoint`` s: a list of ``(chain positions, child body)``.

    Each joint's rotations compose as OpenSim's body-fixed sequence ``rotation1, rotation2,
    rotation3`` (each about its axis as moved by the ones before), which is the serial form when
    the joints of a run have no offset between them. OpenSim refuses collinear axes in one joint
    and Simbody two massless bodies in a row, so each body's joints form at most two runs: the
    last up to three joints with pairwise non-collinear axes ending at the body, the rest ending
    at one massless body ``link_after_theta_<n>`` (``link_after_joint_<n>`` on a chain other than
    ``paper12``). Raises :class:`InputError` where that fails.
    """
    bodies = tuple(model.bodies)
    fb = [model.chain_order.index(model.body_frame_joint[b]) for b in bodies]
    runs, start = [], 0
    for k, end in enumerate(fb):
        seg, tail = list(range(start, end + 1)), []
        for j in reversed(seg):
            jt = model.joints[j]
            nxt = model.joints[tail[0]] if tail else None
            ok = len(tail) < 3 and all(abs(abs(np.dot(jt.axis, model.joints[i].axis)) - 1) > 1e-9 for i in tail)
            ok = ok and (nxt is None or (not np.any(np.asarray(nxt.p0) != 0.0) and
                                         _about_own_axis(nxt.R0, nxt.axis) is not None))
            if not ok:
                break
            tail.insert(0, j)
        head = seg[:len(seg) - len(tail)]
        for j in head[1:] + tail[1:]:
            jt = model.joints[j]
            if np.any(np.asarray(jt.p0) != 0.0) or _about_own_axis(jt.R0, jt.axis) is None or jt.parent != j - 1:
                raise InputError(f"joint {joint_name(jt.number, model)} of body {bodies[k]} cannot be written as "
                                 "an OpenSim CustomJoint")
        if head:
            if len(head) > 3 or any(abs(abs(np.dot(model.joints[a].axis, model.joints[b].axis)) - 1) <= 1e-9
                                    for a in head for b in head if a < b):
                raise InputError(f"the joints of body {bodies[k]} need more than two OpenSim CustomJoints")
            runs.append((head, f"link_after_{joint_name(model.joints[head[-1]].number, model)}"))
        runs.append((tail, bodies[k]))
        start = end + 1
    return runs


def chain_markers(model: ChainModel) -> dict:
    """Markers of the model, ``name: (body, location in the body frame, m)``: the chain points of
    :meth:`servelib.kinematics.ChainState.points` (the body origins, ``model.points``; on
    ``paper12`` hip, sternum, shoulder, wrist, grip) and the racket-head centre ``racket_head``
    (Eq. 10) on the last body, so the GUI draws the chain."""
    out = {pt: (b, np.zeros(3)) for pt, b in zip(model.points, model.bodies)}
    out["racket_head"] = (model.bodies[-1], np.asarray(model.head_local, float))
    return out


def _frame(name, parent, translation, R):
    return [f'            <PhysicalOffsetFrame name="{name}">',
            f'              <socket_parent>{parent}</socket_parent>',
            f'              <translation>{_f(translation)}</translation>',
            f'              <orientation>{_f(xyz_body_fixed(R))}</orientation>',
            '            </PhysicalOffsetFrame>']


def _spare_axes(axes) -> list:
    """Unit axes completing ``axes`` (1 or 2 non-collinear unit vectors) to three independent ones."""
    if len(axes) == 1:
        return list(perp_basis(axes[0]))
    if len(axes) == 2:
        c = np.cross(axes[0], axes[1])
        return [c / np.linalg.norm(c)]
    return []


def _transform_axis(name, coord, axis, func):
    return [f'            <TransformAxis name="{name}">', f'              <coordinates>{coord}</coordinates>',
            f'              <axis>{_f(axis)}</axis>', f'              {func}', '            </TransformAxis>']


def chain_to_osim(model: ChainModel, body: BodyParams, lower, upper, default=None,
                  name: str = "servelib_serve_chain") -> str:
    """The chain and its bodies as an OpenSim 4 model (``.osim`` XML string).

    ``lower``, ``upper`` (n_joints,): coordinate ranges (rad, joint-number order); ``default``
    (n_joints,): default coordinate values (rad; zeros if ``None``). See the module docstring.
    """
    check_body(model, body)
    NJ = model.n_joints
    bodies = tuple(model.bodies)
    lower, upper = np.asarray(lower, float), np.asarray(upper, float)
    default = np.zeros(NJ) if default is None else np.asarray(default, float)
    for nm, a in (("lower", lower), ("upper", upper), ("default", default)):
        if a.shape != (NJ,) or not np.all(np.isfinite(a)):
            raise InputError(f"{nm} must be {NJ} finite angles (rad), got shape {a.shape}")
    runs = joint_runs(model)
    coords = ("Coordinates theta_n are the paper's angles (rad)." if is_paper_chain(model) else
              "Coordinates joint_n are the chain's joint angles (rad): "
              + "; ".join(f"{n} {lab}" for n, lab in enumerate(model.labels, start=1)) + ".")
    out = ['<?xml version="1.0" encoding="UTF-8" ?>', '<OpenSimDocument Version="40600">',
           f'  <Model name="{escape(name)}">',
           f'    <!-- servelib: {escape(chain_header(model))} with the bodies of Sec. 5; convention '
           f'"{escape(model.convention)}"; {escape(body.subject)}; hip at {_f(model.r_hip_B)} m. '
           f'{escape(coords).replace("--", "- -")} -->',
           '    <Ground name="ground"/>', f'    <gravity>{_f(body.g)}</gravity>',
           '    <BodySet name="bodyset">', '      <objects>']
    for _, lk in runs:
        if lk in bodies:
            k = bodies.index(lk)
            Ik = body.inertia_local[k]
            m, c = body.masses[k], body.com_local[k]
            inertia = [Ik[0, 0], Ik[1, 1], Ik[2, 2], Ik[0, 1], Ik[0, 2], Ik[1, 2]]
        else:
            m, c, inertia = 0.0, np.zeros(3), np.zeros(6)
        out += [f'        <Body name="{lk}">', f'          <mass>{_f(m)}</mass>',
                f'          <mass_center>{_f(c)}</mass_center>',
                f'          <inertia>{_f(inertia)}</inertia>', '        </Body>']
    out += ['      </objects>', '    </BodySet>', '    <JointSet name="jointset">', '      <objects>']
    parent_of = "ground"
    for run, child in runs:
        jt0 = model.joints[run[0]]
        parent = "/ground" if parent_of == "ground" else f"/bodyset/{parent_of}"
        p0 = np.asarray(jt0.p0, float) + (np.asarray(model.r_hip_B, float) if jt0.parent < 0 else 0.0)
        out += [f'        <CustomJoint name="joint_{child}">',
                f'          <socket_parent_frame>{parent_of}_offset</socket_parent_frame>',
                f'          <socket_child_frame>{child}_offset</socket_child_frame>', '          <coordinates>']
        for j in run:
            i = model.joints[j].number - 1
            out += [f'            <Coordinate name="{joint_name(i + 1, model)}">',
                    f'              <default_value>{_f(default[i])}</default_value>',
                    f'              <range>{_f([lower[i], upper[i]])}</range>',
                    '              <clamped>false</clamped>', '              <locked>false</locked>',
                    '            </Coordinate>']
        out += ['          </coordinates>', '          <frames>']
        out += _frame(f"{parent_of}_offset", parent, p0, jt0.R0)
        out += _frame(f"{child}_offset", f"/bodyset/{child}", np.zeros(3), np.eye(3))
        out += ['          </frames>', '          <SpatialTransform>']
        axes = [np.asarray(model.joints[j].axis, float) for j in run]
        for r, j in enumerate(run):  # R0 Rot(a, theta) = Rot(a, theta + phi) inside a run
            phi = 0.0 if r == 0 else _about_own_axis(model.joints[j].R0, model.joints[j].axis)
            out += _transform_axis(f"rotation{r + 1}", joint_name(model.joints[j].number, model), axes[r],
                                   f'<LinearFunction name="function"><coefficients>1 {phi!r}</coefficients></LinearFunction>')
        const = '<Constant name="function"><value>0</value></Constant>'
        for r, ax in enumerate(_spare_axes(axes), start=len(run)):
            out += _transform_axis(f"rotation{r + 1}", "", ax, const)
        for r, ax in enumerate(np.eye(3)):
            out += _transform_axis(f"translation{r + 1}", "", ax, const)
        out += ['          </SpatialTransform>', '        </CustomJoint>']
        parent_of = child
    out += ['      </objects>', '    </JointSet>', '    <MarkerSet name="markerset">', '      <objects>']
    for mk, (b, loc) in chain_markers(model).items():
        out += [f'        <Marker name="{mk}">', f'          <socket_parent_frame>/bodyset/{b}</socket_parent_frame>',
                f'          <location>{_f(loc)}</location>', '        </Marker>']
    out += ['      </objects>', '    </MarkerSet>', '  </Model>', '</OpenSimDocument>']
    return "\n".join(out) + "\n"


def storage_text(name: str, t, columns: list, values, in_degrees: bool) -> str:
    """An OpenSim Storage file (``.mot``/``.sto``): header, ``endheader``, a tab-separated table
    with a ``time`` column (s) then ``columns`` (values (N, len(columns)))."""
    t = np.asarray(t, float)
    v = np.asarray(values, float)
    if v.shape != (t.size, len(columns)):
        raise InputError(f"values must have shape ({t.size}, {len(columns)}), got {v.shape}")
    lines = [name, "version=1", f"nRows={t.size}", f"nColumns={len(columns) + 1}",
             f"inDegrees={'yes' if in_degrees else 'no'}", "endheader", "\t".join(["time"] + list(columns))]
    lines += ["\t".join(repr(float(x)) for x in (ti, *row)) for ti, row in zip(t, v)]
    return "\n".join(lines) + "\n"


def coordinate_names(model: ChainModel | None = None) -> list:
    """Coordinate names in joint-number order: ``theta_1 .. theta_12`` on the paper's chain
    (default), ``joint_1 .. joint_<n>`` on another ``model``."""
    if model is None:
        return [joint_name(n) for n in range(1, N_JOINTS + 1)]
    return [joint_name(n, model) for n in range(1, model.n_joints + 1)]


def export_result(folder, r) -> dict:
    """Write ``.osim``, ``.mot`` and ``.sto`` for one :class:`servelib.pipeline.ServeResult` into
    ``folder`` (created if missing) as one set (:class:`servelib.io.Publisher`: the three files are
    staged and swapped in together with their manifest, so a failure or a signal leaves the folder's
    previous export whole). Returns ``{"model", "motion", "forces"}`` paths."""
    from servelib import ik
    from servelib.io import Publisher

    folder = Path(folder)
    if folder.exists() and not folder.is_dir():
        raise InputError(f"export folder '{folder}' is a file, not a folder")
    lim = ik.IKParams.from_data(r.model.convention)
    stem = f"serve_{r.serve}_{r.mode}"
    names = coordinate_names(r.model)
    files = {"model": f"{stem}.osim", "motion": f"{stem}.mot", "forces": f"{stem}.sto"}
    with Publisher(folder, "DIR").open() as pub:
        atomic_write_text(pub.new / files["model"], chain_to_osim(r.model, r.body, lim.lower, lim.upper, r.q[0],
                                                                  name=stem))
        atomic_write_text(pub.new / files["motion"], storage_text(f"{stem}_motion", r.t, names, np.rad2deg(r.q), True))
        atomic_write_text(pub.new / files["forces"], storage_text(f"{stem}_forces", r.t,
                                                                  [n + "_moment" for n in names], r.torques.tau, False))
        pub.commit({"made_by": f"servelib export opensim {folder} --serve {r.serve} --mode {r.mode}",
                    "mode": r.mode, "kind": "opensim export"})
    return {k: folder / f for k, f in files.items()}


def export_serve(folder, serve: str, mode: str = "paper") -> dict:
    """Run the pipeline for ``serve`` in ``mode`` (:func:`servelib.urdf.serve_chain`) and write
    its OpenSim files into ``folder`` (:func:`export_result`)."""
    folder = Path(folder)
    if folder.exists() and not folder.is_dir():
        raise InputError(f"export folder '{folder}' is a file, not a folder")
    _, _, r = serve_chain(serve, mode)
    return export_result(folder, r)
