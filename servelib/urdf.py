"""A chain (default: the 12-DOF chain of Section 2) with the bodies of Section 5 as a URDF file
(``servelib model --urdf FILE [--chain NAME]``).

Every joint of :mod:`servelib.kinematics` is a revolute joint in serial form,
``R_child = R_parent R0 Rot(axis, theta)``, ``o_child = o_parent + R_parent p0``, which is exactly a
URDF ``<joint type="revolute">`` with ``<origin xyz="p0" rpy="rpy(R0)"/>`` and ``<axis xyz="axis"/>``
(URDF ``rpy`` = fixed-axis roll, pitch, yaw: ``R0 = Rz(yaw) Ry(pitch) Rx(roll)``). So the URDF joint
coordinate equals the paper's angle: sign +1, offset 0 for every joint (the elbow's straight-arm
offset ``elbow_straight`` lives in its ``R0``, i.e. in the origin's ``rpy``). The mapping file
beside the URDF (``<file>.mapping.json``) states this per joint so a reader need not trust it.
Joint names: ``theta_<n>`` on the paper's chain ``paper12`` (``n`` = the paper's index),
``joint_<n>`` on any other chain (``n`` = the chain file's joint number; its label is in a comment
before the joint and in the mapping file).

Links: ``ground`` (the body-frame origin below the hip; the root, fixed: the hip stands still at
``r_hip_B``: ``lengths.hip_height`` of ``data/kinematics.toml``, or, with ``serve`` and ``mode``,
the hip position the impact-posture IK chose for that serve, :func:`serve_chain`), one massless link per intermediate joint frame, and the chain's bodies
(``model.bodies``; ``paper12``: ``torso``, ``clavicle``, ``arm``, ``hand``, ``racket``) with mass,
centre of mass and inertia about the centre of mass in the body frame
(:class:`servelib.dynamics.BodyParams`). URDF has no gravity element:
gravity is ``body.g`` (``(0, 0, -9.81)`` m/s^2, z up), recorded in the mapping file.

Units: m, kg, kg m^2, rad.
"""

from __future__ import annotations

import json
import math
import os
from pathlib import Path

from xml.sax.saxutils import escape

import numpy as np

from servelib.dynamics import BodyParams
from servelib.errors import InputError
from servelib.io import atomic_write_text
from servelib.kinematics import ChainModel, default_chain

#: URDF requires a <limit> on revolute joints; servelib imposes none (not physical, never enforced).
_LIMIT = {"lower": -2.0 * math.pi, "upper": 2.0 * math.pi, "effort": 1.0e6, "velocity": 1.0e6}


def joint_name(number: int, model: ChainModel | None = None) -> str:
    """Exported name of joint ``number`` of ``model`` (default: the paper's chain):
    ``theta_<number>`` (the paper's index) on a chain exported with the paper's names
    (``presentation.export``), ``joint_<number>`` on other chains."""
    return f"theta_{number}" if model is None or is_paper_chain(model) else f"joint_{number}"


def is_paper_chain(model: ChainModel) -> bool:
    """Whether ``model``'s exported files keep the paper's names (its file's ``presentation.export``)."""
    return model.presentation.export == "paper"


def rpy_from_matrix(R) -> np.ndarray:
    """URDF roll, pitch, yaw (rad) with ``R = Rz(yaw) Ry(pitch) Rx(roll)`` for a rotation ``R``."""
    R = np.asarray(R, dtype=float)
    sy = math.hypot(R[0, 0], R[1, 0])
    pitch = math.atan2(-R[2, 0], sy)
    if sy > 1e-9:
        roll, yaw = math.atan2(R[2, 1], R[2, 2]), math.atan2(R[1, 0], R[0, 0])
    else:  # gimbal lock: pitch = +-90 deg, put everything in roll
        roll, yaw = math.atan2(-R[1, 2], R[1, 1]), 0.0
    return np.array([roll, pitch, yaw])


def _f(x) -> str:
    return " ".join(repr(float(v)) for v in np.atleast_1d(x))


def _comment(text: str) -> str:
    """``text`` safe inside an XML comment (no ``--``, no markup)."""
    return escape(text).replace("--", "- -")


def check_body(model: ChainModel, body) -> None:
    """:class:`InputError` unless ``body`` is a :class:`BodyParams` with one entry per body of
    ``model``."""
    if not isinstance(body, BodyParams):
        raise InputError(f"body must be a BodyParams, got {type(body).__name__}")
    if len(body.masses) != len(model.bodies):
        raise InputError(f"body has {len(body.masses)} bodies but the chain {model.name!r} has "
                         f"{len(model.bodies)} ({', '.join(model.bodies)})")


def chain_header(model: ChainModel) -> str:
    """The chain's description in the exported files' first comment."""
    if is_paper_chain(model):
        return "12-DOF serve chain (Sec. 2)"
    return f"chain {model.name} ({model.n_joints} revolute joints, data/chains/{model.name}.toml)"


def chain_to_urdf(model: ChainModel, body: BodyParams, name: str = "servelib_serve_chain") -> str:
    """The chain and its bodies as URDF XML (a string). See the module docstring."""
    check_body(model, body)
    bodies = tuple(model.bodies)
    paper = is_paper_chain(model)
    frame_of = {model.body_frame_joint[b]: k for k, b in enumerate(bodies)}
    child = [bodies[frame_of[jt.number]] if jt.number in frame_of else f"link_after_{joint_name(jt.number, model)}"
             for jt in model.joints]
    coords = "the paper's angles" if paper else "the chain's joint angles"
    lines = ['<?xml version="1.0"?>',
             f'<!-- servelib: {chain_header(model)} with the bodies of Sec. 5; convention '
             f'"{model.convention}"; {body.subject}. Joint coordinates = {coords} (rad); '
             f'gravity {_f(body.g)} m/s^2 (not part of URDF). -->',
             f'<robot name="{name}">', '  <link name="ground"/>']
    for j, jt in enumerate(model.joints):
        lk = child[j]
        if lk in bodies:
            k = bodies.index(lk)
            Ik = body.inertia_local[k]
            lines += [f'  <link name="{lk}">', '    <inertial>',
                      f'      <origin xyz="{_f(body.com_local[k])}" rpy="0 0 0"/>',
                      f'      <mass value="{_f(body.masses[k])}"/>',
                      f'      <inertia ixx="{_f(Ik[0, 0])}" ixy="{_f(Ik[0, 1])}" ixz="{_f(Ik[0, 2])}" '
                      f'iyy="{_f(Ik[1, 1])}" iyz="{_f(Ik[1, 2])}" izz="{_f(Ik[2, 2])}"/>',
                      '    </inertial>', '  </link>']
        else:
            lines.append(f'  <link name="{lk}"/>')
        parent = "ground" if jt.parent < 0 else child[jt.parent]
        xyz = np.asarray(jt.p0, float) + (np.asarray(model.r_hip_B, float) if jt.parent < 0 else 0.0)
        if not paper:
            lines.append(f'  <!-- joint {jt.number}: {_comment(jt.label)} -->')
        lines += [f'  <joint name="{joint_name(jt.number, model)}" type="revolute">',
                  f'    <parent link="{parent}"/>', f'    <child link="{lk}"/>',
                  f'    <origin xyz="{_f(xyz)}" rpy="{_f(rpy_from_matrix(jt.R0))}"/>',
                  f'    <axis xyz="{_f(jt.axis)}"/>',
                  '    <limit lower="{lower!r}" upper="{upper!r}" effort="{effort!r}" velocity="{velocity!r}"/>'
                  .format(**_LIMIT), '  </joint>']
    lines.append('</robot>')
    return "\n".join(lines) + "\n"


def serve_chain(serve: str, mode: str = "paper"):
    """The chain with the hip where the impact-posture IK put it for one serve, and its bodies.

    Runs :func:`servelib.pipeline.run` for ``serve`` alone in ``mode`` (the ball launch of Sec. 3,
    the impact model and IK, the swing of Sec. 4 and its torques) and returns
    ``(model, body, result)``: the :class:`ChainModel` with ``r_hip_B`` of that serve's posture
    (``data/ik.toml`` ``hip.mode = "free"`` makes the hip height an IK variable), its
    :class:`BodyParams` and the :class:`servelib.pipeline.ServeResult`. Chain convention: the
    pipeline's (``default.convention`` of ``data/kinematics.toml``).
    """
    from servelib import pipeline  # the pipeline imports this module's neighbours, not this module

    if serve not in pipeline.SERVES:
        raise InputError(f"serve must be one of {pipeline.SERVES}, got {serve!r}")
    if mode not in pipeline.MODES:
        raise InputError(f"mode must be one of {pipeline.MODES}, got {mode!r}")
    r = pipeline.run(mode, (serve,)).serves[serve]
    return r.model, r.body, r


def placed_chain(convention: str | None = None, serve: str | None = None, mode: str | None = None,
                 chain: str | None = None):
    """``(model, body, placement)`` for the exporters: the data's chain ``chain`` (default
    ``paper12``; hip at ``lengths.hip_height``) without ``serve``, else :func:`serve_chain`
    (``mode`` default ``"paper"``; ``convention`` must then be ``None``, and the chain the
    pipeline's). ``placement`` describes the root for the mapping files: serve, mode and hip
    position ``r_hip_B`` (m). See :func:`placed_serve` for the serve's result as well."""
    model, body, place, _ = placed_serve(convention, serve, mode, chain)
    return model, body, place


def placed_serve(convention: str | None = None, serve: str | None = None, mode: str | None = None,
                 chain: str | None = None):
    """:func:`placed_chain` and the serve's :class:`servelib.pipeline.ServeResult` (``None``
    without ``serve``): ``(model, body, placement, result)``."""
    if serve is None:
        if mode is not None:
            raise InputError(f"mode {mode!r} places the hip of a serve: give serve as well (one of flat, slice, kick)")
        model = ChainModel.from_data(convention, chain=chain)
        body = BodyParams.from_data(model)
        result = None
    else:
        if chain not in (None, default_chain()):
            raise InputError(f"chain {chain!r} cannot be combined with serve: the pipeline's serves run on "
                             f"the chain {default_chain()!r}")
        if convention is not None:
            raise InputError("convention cannot be combined with serve: a serve's hip comes from the "
                             "pipeline, which uses data/kinematics.toml's default convention")
        model, body, result = serve_chain(serve, mode or "paper")
    place = {"serve": serve, "mode": (mode or "paper") if serve else None,
             "r_hip_B": [float(v) for v in model.r_hip_B]}
    return model, body, place, result


def joint_mapping(model: ChainModel, body: BodyParams | None = None, placement: dict | None = None) -> dict:
    """Chain angle -> URDF joint coordinate, per joint: ``q_urdf = sign * theta + offset`` (rad).

    On ``paper12`` each entry names the paper's joint (``paper_joint``); on another chain the
    chain's joint number (``joint``) and its label (``label``), and ``chain`` names the chain."""
    root = joint_name(model.joints[0].number, model)
    if is_paper_chain(model):
        out = {"formula": "q_urdf = sign * theta_paper + offset (rad)"}
        joints = [{"paper_joint": n, "urdf_joint": joint_name(n), "sign": 1, "offset": 0.0}
                  for n in range(1, model.n_joints + 1)]
    else:
        out = {"formula": "q_urdf = sign * q_chain + offset (rad)", "chain": model.name}
        joints = [{"joint": n, "label": lab, "urdf_joint": joint_name(n, model), "sign": 1, "offset": 0.0}
                  for n, lab in zip(range(1, model.n_joints + 1), model.labels)]
    return finish_mapping(out, model, f"fixed: link 'ground' is the body-frame origin; joint {root} sits at the hip "
                          "r_hip_B", joints, body, placement)


def finish_mapping(out: dict, model: ChainModel, root: str, joints: list, body: BodyParams | None,
                   placement: dict | None) -> dict:
    """The keys every engine's joint mapping shares, after its own ``formula`` (and ``chain``):
    ``convention``, ``root`` (how the file fixes the chain's root), ``r_hip_B`` (m), ``joints``,
    and ``gravity`` (m/s^2) and ``placement`` when given."""
    out.update({"convention": model.convention, "root": root, "r_hip_B": [float(v) for v in model.r_hip_B],
                "joints": joints})
    if body is not None:
        out["gravity"] = [float(v) for v in body.g]
    if placement is not None:
        out["placement"] = placement
    return out


def mapping_path(path) -> Path:
    """Where :func:`write_urdf` puts the mapping beside the URDF: ``<file>.mapping.json``."""
    p = Path(path)
    return p.with_name(p.name + ".mapping.json")


def check_output_file(path, what: str) -> Path:
    """``path`` as a :class:`Path` naming a file in an existing folder, or :class:`InputError`."""
    p = Path(os.fspath(path))
    if not p.name or p.is_dir():
        raise InputError(f"{what} path must name a file, got '{path}'")
    if not p.parent.resolve().is_dir():
        raise InputError(f"{what} path's folder '{p.parent}' does not exist")
    return p


def write_urdf(path, convention: str | None = None, serve: str | None = None, mode: str | None = None,
               chain: str | None = None) -> Path:
    """Write the chain ``chain`` (``data/chains/<chain>.toml``, default ``paper12`` with the
    ``data/kinematics.toml`` convention ``convention``) and the bodies of ``data/body.toml`` as URDF
    to ``path``, and the joint mapping to ``<path>.mapping.json``.

    With ``serve`` (and ``mode``, default ``"paper"``) the hip sits where that serve's IK put it
    (:func:`placed_chain`); the mapping records the placement. Both files are written atomically (:func:`servelib.io.atomic_write_text`). Returns the
    URDF path. Raises :class:`InputError` if the folder does not exist.
    """
    p = check_output_file(path, "urdf")
    model, body, place = placed_chain(convention, serve, mode, chain)
    atomic_write_text(p, chain_to_urdf(model, body))
    atomic_write_text(mapping_path(p), json.dumps(joint_mapping(model, body, place), indent=2) + "\n")
    return p
