"""Joint torque generators: ``tau = a+ T+ f(qd / w_max) - a- T- f(-qd / w_max)``, activations in [0, 1].

Each actuated joint has two generators, one in the joint's ``+`` sense (capacity ``T+``) and one in
its ``-`` sense (``T-``), the agonist and antagonist torque generators of joint-level predictive
simulations (Anderson & Pandy 2001, J Biomech Eng 123(5):381-390, use muscles; the torque-actuated
form is that of Ackermann & van den Bogert 2010, J Biomech 43(6):1055-1060, and of Anderson,
Madigan & Nussbaum 2007, J Biomech 40(14):3105-3113, for the torque-velocity capacity). The
Hill-type factor of a generator shortening at ``x = speed / w_max`` (its own sense) is

* concentric ``x >= 0``: ``f = max(0, (1 - x) / (1 + x / k))`` (Hill 1938's hyperbola, curvature ``k``);
* eccentric ``x < 0``: ``f = e - (e - 1) c / (c - x)``, ``c = (e - 1) / (1 + 1 / k)``: rising from 1
  to the plateau ``e`` with the concentric branch's slope at ``x = 0`` (continuously differentiable).

Capacities are per joint in the chain file's ``[actuators]`` (``positive``, ``negative`` in N m,
``max_speed`` in deg/s; ``curvature``, ``eccentric``): no torque-angle dependence. The functions
use only arithmetic and a branch select, so they evaluate numpy arrays and CasADi symbols alike.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from servelib.errors import DataFileError
from servelib.kinematics import ChainModel, load_chain


@dataclass(frozen=True)
class ActuatorParams:
    """Torque generators of one chain (module docstring).

    Attributes
    ----------
    positive, negative : ndarray (n_joints,)
        Isometric capacities ``T+``, ``T-``, N m (0 on a joint without generators).
    max_speed : ndarray (n_joints,)
        ``w_max``, rad/s.
    curvature, eccentric : float
        Hill's ``k`` and the eccentric plateau ``e``.
    source : str
        Where the values come from (the chain file).
    """

    positive: np.ndarray
    negative: np.ndarray
    max_speed: np.ndarray
    curvature: float
    eccentric: float
    source: str = ""

    @classmethod
    def for_model(cls, model: ChainModel) -> "ActuatorParams":
        """The ``[actuators]`` table of ``model``'s chain file."""
        spec = load_chain(model.name)
        n = model.n_joints
        if "actuators.positive" not in spec:
            raise DataFileError(f"{spec.path.name}: the predictive law needs an [actuators] table "
                                f"(positive, negative, max_speed, curvature, eccentric)")
        pos = spec.array("actuators.positive", "N m", (n,), 0.0, 1e4)
        neg = spec.array("actuators.negative", "N m", (n,), 0.0, 1e4)
        wmax = np.deg2rad(spec.array("actuators.max_speed", "deg/s", (n,), 1e-3, 1e5))
        k = spec.number("actuators.curvature", "1", 0.01, 10.0)
        e = spec.number("actuators.eccentric", "1", 1.0, 3.0)
        return cls(pos, neg, wmax, k, e, source=spec.path.name)

    def check_actuated(self, free) -> None:
        """Every free joint needs both generators (capacity > 0)."""
        free = np.asarray(free, bool)
        bad = np.flatnonzero(free & ((self.positive <= 0) | (self.negative <= 0)))
        if bad.size:
            raise DataFileError(f"{self.source}: actuators.positive and actuators.negative must be > 0 N m on "
                                f"every moving joint; joints {(bad + 1).tolist()} have none")


def _symbolic(x) -> bool:
    return type(x).__module__.startswith("casadi")


def velocity_factor(x, k: float, e: float):
    """Hill-type factor ``f(x)`` of a generator shortening at ``x = speed / w_max`` (module
    docstring); numpy arrays or CasADi scalars."""
    c = (e - 1.0) / (1.0 + 1.0 / k)
    conc = (1.0 - x) / (1.0 + x / k)
    if _symbolic(x):
        import casadi

        ecc = e - (e - 1.0) * c / (c - casadi.fmin(x, 0.0))
        return casadi.if_else(x >= 0, casadi.fmax(conc, 0.0), ecc)
    x = np.asarray(x, float)
    with np.errstate(divide="ignore", invalid="ignore"):
        ecc = e - (e - 1.0) * c / (c - np.minimum(x, 0.0))
    return np.where(x >= 0, np.maximum(conc, 0.0), ecc)


def generator_torque(p: ActuatorParams, j: int, a_pos, a_neg, qd):
    """``tau_j = a+ T+ f(qd / w_max) - a- T- f(-qd / w_max)`` of joint index ``j`` (0-based), N m."""
    w = p.max_speed[j]
    return (a_pos * p.positive[j] * velocity_factor(qd / w, p.curvature, p.eccentric)
            - a_neg * p.negative[j] * velocity_factor(-qd / w, p.curvature, p.eccentric))


def capacity(p: ActuatorParams, qd) -> tuple:
    """``(T+ f(qd/w_max), T- f(-qd/w_max))`` (N m, numpy, shape of ``qd`` (..., n_joints)): the largest
    torque in each sense at joint speeds ``qd`` (rad/s)."""
    qd = np.asarray(qd, float)
    x = qd / p.max_speed
    return (p.positive * velocity_factor(x, p.curvature, p.eccentric),
            p.negative * velocity_factor(-x, p.curvature, p.eccentric))
