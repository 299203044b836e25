"""A chain (default: the 12-DOF chain of Section 2) with the bodies of Section 5 as MuJoCo MJCF
(``servelib model --mjcf FILE [--chain NAME]``).

MuJoCo rejects moving bodies without mass, so the file has one MuJoCo body per servelib body
(the chain's ``model.bodies``; :data:`servelib.kinematics.BODIES` on ``paper12``) holding all the
hinges that lead to it: MuJoCo composes the
hinges of one body in the order listed, each about its axis as moved by the hinges before it,
``R_body = R_parent R_pos Rot(a_1, q_1) Rot(a_2, q_2) ...``, which is the serial form
``R_child = R_parent R0 Rot(axis, theta)`` of :mod:`servelib.kinematics` when the joints in between
have no offset. Per body on ``paper12`` (joints ``theta_<n>``; another chain's are ``joint_<n>``,
:func:`servelib.urdf.joint_name`):

========  ===========================  ==========================================================
body      hinges (paper numbers)       body ``pos`` in the parent body (m)
========  ===========================  ==========================================================
torso     3 (z), 2 (x), 1 (y)          the hip ``r_hip_B`` (world body = body-frame origin)
clavicle  5 (z), 4 (-y)                sternal notch ``L_torso e_z``
arm       6 (x), 7 (elbow hinge), 8    shoulder ``L_clav e_x``
hand      10 (z), 9 (y)                wrist ``L_distal_arm e_x``
racket    11 (palm), 12 (thumb)        grip ``L_hand e_x``
========  ===========================  ==========================================================

A fixed pre-rotation ``R0`` of a joint that is not first in its body must be a rotation about
the joint's own axis (the elbow's ``Rot(hinge, -elbow_straight)``): then
``R0 Rot(a, theta) = Rot(a, theta - phi0)`` with ``phi0`` the straight-arm angle, written as the
hinge's ``ref = phi0`` (MuJoCo rotates by ``qpos - ref``). So ``qpos`` equals the paper's angle
for every joint (sign +1, offset 0); the mapping beside the file (``<file>.mapping.json``)
states this per joint with the ``qpos`` address. A pre-rotation of the first joint of a body is
the body's ``quat``.

Mass properties: ``<inertial pos= mass= fullinertia=>`` of :class:`servelib.dynamics.BodyParams`
(centre of mass and inertia about it, body frame), ``inertiafromgeom="false"``; the capsules are
for viewing only (no contacts, no mass). No damping, armature, friction or springs, so
``mj_inverse`` returns servelib's generalized forces. Gravity is ``body.g`` (``data/body.toml``).
A site ``racket_head`` marks the racket-head centre (Eq. 10). With a serve, keyframes
``swing_start`` and ``impact`` hold its postures ``q(0)`` and ``q(T)``.

MuJoCo warns on loading ("Inertia matrix is too close to singular ... at DOF 5"): its reference
configuration ``qpos0`` (every hinge at zero rotation) has the elbow straight, where theta_6 and
theta_8 turn about the same line through the shoulder, so the mass matrix is singular there.
The swings keep the elbow bent (theta_7 at most about 171 deg); load a keyframe to start from one.

Units: m, kg, kg m^2, rad (``<compiler angle="radian">``).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from servelib.dynamics import BodyParams
from servelib.errors import InputError
from servelib.io import atomic_write_text
from servelib.kinematics import ChainModel
from servelib.urdf import (chain_header, check_body, check_output_file, finish_mapping, is_paper_chain, joint_name,
                           mapping_path, placed_serve)

#: Radius (m) of the capsules drawn for each body. Drawing only: no contact, no mass.
VIEW_RADIUS = 0.02
#: MJCF ``timestep`` (s) written into the file for MuJoCo's own simulation (not used by servelib).
TIMESTEP = 0.001


def _f(x) -> str:
    return " ".join(repr(float(v)) for v in np.atleast_1d(x))


def quat_from_matrix(R) -> np.ndarray:
    """Unit quaternion ``(w, x, y, z)`` (MuJoCo's order) of a rotation matrix ``R`` (3, 3)."""
    R = np.asarray(R, dtype=float)
    t = np.trace(R)
    cand = [1.0 + t, 1.0 + 2 * R[0, 0] - t, 1.0 + 2 * R[1, 1] - t, 1.0 + 2 * R[2, 2] - t]
    i = int(np.argmax(cand))
    r = 0.5 * np.sqrt(cand[i])
    if i == 0:
        q = [r, (R[2, 1] - R[1, 2]) / (4 * r), (R[0, 2] - R[2, 0]) / (4 * r), (R[1, 0] - R[0, 1]) / (4 * r)]
    elif i == 1:
        q = [(R[2, 1] - R[1, 2]) / (4 * r), r, (R[0, 1] + R[1, 0]) / (4 * r), (R[0, 2] + R[2, 0]) / (4 * r)]
    elif i == 2:
        q = [(R[0, 2] - R[2, 0]) / (4 * r), (R[0, 1] + R[1, 0]) / (4 * r), r, (R[1, 2] + R[2, 1]) / (4 * r)]
    else:
        q = [(R[1, 0] - R[0, 1]) / (4 * r), (R[0, 2] + R[2, 0]) / (4 * r), (R[1, 2] + R[2, 1]) / (4 * r), r]
    q = np.array(q)
    return q / np.linalg.norm(q)


def _angle_about(R0, axis) -> float | None:
    """``phi`` with ``R0 = Rot(axis, phi)``, or ``None`` if ``R0`` is no rotation about ``axis``."""
    a = np.asarray(axis, float)
    if not np.allclose(R0 @ a, a, atol=1e-12):
        return None
    e1 = np.cross(a, np.eye(3)[np.argmin(np.abs(a))])
    e1 /= np.linalg.norm(e1)
    r = R0 @ e1
    phi = float(np.arctan2(np.cross(e1, r) @ a, e1 @ r))
    c, s = np.cos(phi), np.sin(phi)
    K = np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
    if not np.allclose(np.eye(3) + s * K + (1 - c) * K @ K, R0, atol=1e-12):
        return None
    return phi


def body_groups(model: ChainModel) -> list:
    """Chain positions of the joints of each MuJoCo body, ``model.bodies`` order.

    Raises :class:`InputError` if a joint inside a group has an offset or a pre-rotation that is
    not about its own axis (then MuJoCo would need a massless body in between)."""
    bodies = tuple(model.bodies)
    fb = [model.chain_order.index(model.body_frame_joint[b]) for b in bodies]
    groups, start = [], 0
    for k, end in enumerate(fb):
        g = list(range(start, end + 1))
        for j in g[1:]:
            jt = model.joints[j]
            if jt.parent != j - 1 or np.any(np.asarray(jt.p0) != 0.0) or (
                    not np.allclose(jt.R0, np.eye(3), atol=0) and _angle_about(jt.R0, jt.axis) is None):
                raise InputError(f"joint {joint_name(jt.number, model)} inside body {bodies[k]} needs an offset or a "
                                 "pre-rotation off its axis: not representable as hinges of one MuJoCo body")
        if model.joints[g[0]].parent != (g[0] - 1):
            raise InputError(f"joint {joint_name(model.joints[g[0]].number, model)} does not follow its "
                             "predecessor in the chain")
        groups.append(g)
        start = end + 1
    return groups


def _segment_end(model: ChainModel, k: int, groups) -> np.ndarray:
    """End of body ``k``'s drawn capsule in its frame: the next body's origin, or the racket head."""
    if k + 1 < len(groups):
        return np.asarray(model.joints[groups[k + 1][0]].p0, float)
    return np.asarray(model.head_local, float)


def chain_to_mjcf(model: ChainModel, body: BodyParams, name: str = "servelib_serve_chain",
                  keyframes: dict | None = None) -> str:
    """The chain and its bodies as MJCF XML (a string). See the module docstring.

    ``keyframes``: optional ``{name: q}`` with ``q`` (n_joints,) joint angles (rad, joint-number
    order), written as MJCF ``<key>`` s (e.g. the swing's start and impact postures).
    """
    check_body(model, body)
    bodies = tuple(model.bodies)
    groups = body_groups(model)
    coords = "the paper's angles" if is_paper_chain(model) else "the chain's joint angles"
    lines = ['<?xml version="1.0"?>',
             f'<!-- servelib: {chain_header(model)} with the bodies of Sec. 5; convention '
             f'"{model.convention}"; {body.subject}; hip at {_f(model.r_hip_B)} m. qpos = {coords} '
             '(rad); see the mapping file beside this one. -->',
             f'<mujoco model="{name}">',
             '  <compiler angle="radian" inertiafromgeom="false" autolimits="true"/>',
             f'  <option gravity="{_f(body.g)}" timestep="{TIMESTEP!r}" integrator="RK4">',
             '    <flag contact="disable"/>', '  </option>',
             '  <default>', '    <joint type="hinge" damping="0" armature="0" frictionloss="0" stiffness="0" limited="false"/>',
             f'    <geom type="capsule" size="{VIEW_RADIUS!r}" contype="0" conaffinity="0" density="0"/>',
             '  </default>', '  <worldbody>']
    indent = "    "
    for k, g in enumerate(groups):
        first = model.joints[g[0]]
        pos = np.asarray(first.p0, float) + (np.asarray(model.r_hip_B, float) if first.parent < 0 else 0.0)
        quat = "" if np.array_equal(first.R0, np.eye(3)) else f' quat="{_f(quat_from_matrix(first.R0))}"'
        lines.append(f'{indent}<body name="{bodies[k]}" pos="{_f(pos)}"{quat}>')
        Ik = body.inertia_local[k]
        lines.append(f'{indent}  <inertial pos="{_f(body.com_local[k])}" mass="{_f(body.masses[k])}" '
                     f'fullinertia="{_f([Ik[0, 0], Ik[1, 1], Ik[2, 2], Ik[0, 1], Ik[0, 2], Ik[1, 2]])}"/>')
        for j in g:
            jt = model.joints[j]
            ref = ""
            if j != g[0] and not np.array_equal(jt.R0, np.eye(3)):
                ref = f' ref="{-_angle_about(jt.R0, jt.axis)!r}"'  # R0 Rot(a, q) = Rot(a, q - ref)
            lines.append(f'{indent}  <joint name="{joint_name(jt.number, model)}" pos="0 0 0" axis="{_f(jt.axis)}"{ref}/>')
        lines.append(f'{indent}  <geom name="{bodies[k]}_segment" fromto="0 0 0 {_f(_segment_end(model, k, groups))}"/>')
        if k == len(groups) - 1:
            lines.append(f'{indent}  <site name="racket_head" pos="{_f(model.head_local)}"/>')
        indent += "  "
    for k in reversed(range(len(groups))):
        indent = indent[:-2]
        lines.append(f"{indent}</body>")
    lines.append('  </worldbody>')
    if keyframes:
        lines.append('  <keyframe>')
        for kname, q in keyframes.items():
            q = np.asarray(q, float)
            if q.shape != (model.n_joints,) or not np.all(np.isfinite(q)):
                raise InputError(f"keyframe {kname!r} must be {model.n_joints} finite joint angles (rad), got shape {q.shape}")
            qpos = q[[n - 1 for n in model.chain_order]]  # qpos order = chain order, qpos = theta
            lines.append(f'    <key name="{kname}" qpos="{_f(qpos)}"/>')
        lines.append('  </keyframe>')
    lines.append('</mujoco>')
    return "\n".join(lines) + "\n"


def joint_mapping(model: ChainModel, body: BodyParams | None = None, placement: dict | None = None) -> dict:
    """Chain angle -> MuJoCo ``qpos``, per joint: ``qpos[address] = sign * theta + offset`` (rad).

    ``address`` is the joint's index in ``qpos`` (and ``qvel``, ``qfrc_*``): the order of the
    hinges in the file, i.e. the chain order (``model.chain_order``). ``ref`` (rad) is the
    hinge's MJCF ``ref``: MuJoCo rotates by ``qpos - ref`` about the axis. Entries name the
    paper's joint (``paper_joint``) on ``paper12``, else the chain's joint number (``joint``) and
    its ``label``.
    """
    groups = body_groups(model)
    refs = {}
    for g in groups:
        for j in g[1:]:
            jt = model.joints[j]
            if not np.array_equal(jt.R0, np.eye(3)):
                refs[jt.number] = -_angle_about(jt.R0, jt.axis)
    order = tuple(model.chain_order)
    root = f"body '{model.bodies[0]}' (joint {joint_name(order[0], model)})"
    if is_paper_chain(model):
        out = {"formula": "qpos[address] = sign * theta_paper + offset (rad)"}
        joints = [{"paper_joint": n, "mujoco_joint": joint_name(n), "address": order.index(n),
                   "sign": 1, "offset": 0.0, "ref": float(refs.get(n, 0.0))} for n in range(1, len(order) + 1)]
    else:
        out = {"formula": "qpos[address] = sign * q_chain + offset (rad)", "chain": model.name}
        joints = [{"joint": n, "label": lab, "mujoco_joint": joint_name(n, model), "address": order.index(n),
                   "sign": 1, "offset": 0.0, "ref": float(refs.get(n, 0.0))}
                  for n, lab in zip(range(1, len(order) + 1), model.labels)]
    return finish_mapping(out, model, f"fixed: the world body is the body-frame origin; {root} sits at the hip r_hip_B",
                          joints, body, placement)


def write_mjcf(path, convention: str | None = None, serve: str | None = None, mode: str | None = None,
               chain: str | None = None) -> Path:
    """Write the chain ``chain`` (``data/chains/<chain>.toml``, default ``paper12``) and the bodies
    of ``data/body.toml`` as MJCF to ``path`` and the joint mapping to ``<path>.mapping.json``
    (both atomically).

    Without ``serve`` the hip is at ``lengths.hip_height`` (``data/kinematics.toml``, convention
    ``convention``); with ``serve`` (``mode`` default ``"paper"``) where that serve's IK put it
    (:func:`servelib.urdf.placed_chain`). Returns the MJCF path. Raises :class:`InputError` if
    the folder does not exist.
    """
    p = check_output_file(path, "mjcf")
    model, body, place, result = placed_serve(convention, serve, mode, chain)
    keys = None if result is None else {"swing_start": result.q[0], "impact": result.q[-1]}
    atomic_write_text(p, chain_to_mjcf(model, body, keyframes=keys))
    atomic_write_text(mapping_path(p), json.dumps(joint_mapping(model, body, place), indent=2) + "\n")
    return p
