"""Ball flight and aim for the serve (floor 2; paper Section 3, Eqs. 13-21).

Frame: the paper's court frame (see :mod:`servelib.court`): ``x`` toward the server's dominant side,
``x = 0`` on the centre service line, ``y`` toward the net from the server's baseline, ``z`` up.
SI units; spins in rad/s; launch angles in radians.

Modules (imports run one way, each module only from those above it):

* :mod:`servelib.aero.coefficients`: the ball, the air and gravity (:class:`BallParams`), model and
  solver settings and input limits (:class:`AeroParams`), the coefficient laws (vacuum,
  robinson2018, constant) in the spin perpendicular to the velocity (:func:`spin_perpendicular`,
  :func:`coefficients`, :func:`aerodynamic_acceleration`);
* :mod:`servelib.aero.flight`: :func:`fly`, the DOP853 reference and fast RK4 paths (N balls at
  once: :func:`fly_batch`, :class:`Flights`), the landing
  (centre at z = 0), the bounce (centre at z = R) and the net crossing (:class:`Flight`,
  :class:`NetCrossing`);
* :mod:`servelib.aero.aim`: launch direction, the vacuum closed-form aim, :func:`solve_aim` and
  :func:`solve_aim_batch` (N aims at once);
* :mod:`servelib.aero.paper`: the paper's serves (:class:`ServeSpec`), the impact-point and
  free-g fits, the pipeline's launches (:func:`serve_launches`) and :func:`compare_with_paper`.

``from servelib import aero; aero.fly(...)`` works for every public name listed in ``__all__``.
"""

from servelib.aero.coefficients import (AIM_AT, METHODS, MODELS, MODES, SERVES, TARGET_NAMES, AeroParams,
                                        BallLimits, BallParams, aerodynamic_acceleration, check_spin,
                                        check_velocity, coefficient_law, coefficients, model_name,
                                        spin_perpendicular)
from servelib.aero.flight import (HERMITE_MAX_ITERATIONS, Flight, Flights, NetCrossing, NoLanding, check_r0,
                                  fast_accel, fast_accel_batch, fast_landing, fast_landing_batch, fly, fly_batch,
                                  per_ball, reference_rhs)
from servelib.aero.aim import (BACKTRACK_STEPS, CLOSEST_APPROACH_MAX_EVALUATIONS, ELEVATION_MARGIN,
                               AimSolution, launch_direction, solve_aim, solve_aim_batch, vacuum_aim_angles)
from servelib.aero.paper import (FIT_HEIGHT_MARGIN, FIT_MAX_EVALUATIONS, FIT_START, FIT_START_MARGIN,
                                 FIT_TOLERANCE, NO_LANDING_POINT, GravityFit, ImpactPointFit, PaperComparison,
                                 PaperRow, ServeLaunch, ServeSpec, compare_with_paper, fit_gravity,
                                 fit_impact_point, paper_gravity_fit, paper_impact_fit, serve_launches,
                                 vacuum_landing)

__all__ = [
    # coefficients
    "AIM_AT", "METHODS", "MODELS", "MODES", "SERVES", "TARGET_NAMES", "AeroParams", "BallLimits", "BallParams",
    "aerodynamic_acceleration", "check_spin", "check_velocity", "coefficient_law", "coefficients", "model_name",
    "spin_perpendicular",
    # flight
    "HERMITE_MAX_ITERATIONS", "Flight", "Flights", "NetCrossing", "NoLanding", "check_r0", "fast_accel",
    "fast_accel_batch", "fast_landing", "fast_landing_batch", "fly", "fly_batch", "per_ball", "reference_rhs",
    # aim
    "BACKTRACK_STEPS", "CLOSEST_APPROACH_MAX_EVALUATIONS", "ELEVATION_MARGIN", "AimSolution", "launch_direction",
    "solve_aim", "solve_aim_batch", "vacuum_aim_angles",
    # paper
    "FIT_HEIGHT_MARGIN", "FIT_MAX_EVALUATIONS", "FIT_START", "FIT_START_MARGIN", "FIT_TOLERANCE", "NO_LANDING_POINT",
    "GravityFit", "ImpactPointFit", "PaperComparison", "PaperRow", "ServeLaunch", "ServeSpec", "compare_with_paper",
    "fit_gravity", "fit_impact_point", "paper_gravity_fit", "paper_impact_fit", "serve_launches", "vacuum_landing",
]
