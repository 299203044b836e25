"""Checks a chain file's test shares with every other chain: the body frames of servelib's forward
kinematics against Pinocchio's frames of the chain's URDF export."""

from __future__ import annotations

import numpy as np


def assert_frames_equal_pinocchio(pin, model, pm, pd, idx, q, atol: float = 1e-12) -> None:
    """Every body's origin and rotation of :func:`servelib.kinematics.forward_kinematics` at each
    row of ``q`` equal Pinocchio's frame of that body (``idx``: the URDF joints' positions in
    Pinocchio's configuration, in joint-number order); ``atol`` in m and in rotation entries."""
    from servelib import kinematics

    st = kinematics.forward_kinematics(model, q)
    for i in range(len(q)):
        x = np.zeros(pm.nq)
        x[idx] = q[i]
        pin.forwardKinematics(pm, pd, x)
        pin.updateFramePlacements(pm, pd)
        for k, b in enumerate(model.bodies):
            f = pd.oMf[pm.getFrameId(b)]
            np.testing.assert_allclose(f.translation, st.o_body[i, k], rtol=0, atol=atol, err_msg=b)
            np.testing.assert_allclose(f.rotation, st.R_body[i, k], rtol=0, atol=atol, err_msg=b)
