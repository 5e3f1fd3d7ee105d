"""python-control analyses of the closed loop, one question a module.

- :mod:`.systems`: the plant, a controller and their interconnection as python-control
  ``nlsys``, and the range-normalized loop (eq. polar_bicycle_singular), from the
  package's own right-hand sides;
- :mod:`.linearization`: what the loop looks like near the target: ``control.linearize``
  at the origin against the hand-derived Jacobian (``docs/linearization.md``), their
  eigenvalues and damping;
- :mod:`.decay`: how fast it converges: Theorem 1's rate, the slowest eigenvalue's and
  the rate fitted to a simulated trajectory's tail;
- :mod:`.brockett`: why nothing smooth works in Cartesian coordinates: the rank of the
  plant's controllability matrix at rest and in motion;
- :mod:`.crosscheck`: python-control's closed loop against bikepark's simulator;
- :mod:`.gain_sets`: all of it for one gain set, and a batch (:func:`analyze`).

The public names of the modules are re-exported here. python-control (which imports
matplotlib) is imported only inside the functions that need it.
"""

from .brockett import OPERATING_POINTS, RANK_RTOL, Controllability, controllability
from .crosscheck import (
    CROSS_CHECK_ATOL,
    CROSS_CHECK_RESOLUTION,
    CROSS_CHECK_RTOL,
    CrossCheck,
    bounded,
    cross_check,
    cross_check_paper_cases,
)
from .decay import (
    DOP853_STABILITY_RADIUS,
    FIT_ATOL,
    FIT_DECAY_FACTOR,
    FIT_FLOOR,
    FIT_FRACTION,
    FIT_MAX_K1_T,
    FIT_RTOL,
    FIT_SAMPLES,
    RATE_FLAG_RTOL,
    REFERENCE_INITIAL,
    Rates,
    below_guarantee,
    fit_decay_rate,
    rate_case,
    rate_fit_min_steps,
    rates,
    theta_norm,
)
from .gain_sets import Analysis, GainSetAnalysis, analyze, analyze_gain_set, check_gain_set
from .linearization import (
    LINEARIZE_EPS,
    damp,
    linearize_normalized,
    normalized_jacobian,
    sorted_eigenvalues,
)
from .systems import (
    NORMALIZED_STATES,
    closed_loop_cartesian,
    closed_loop_normalized,
    controller_system,
    gain_params,
    import_control,
    normalized_rhs,
    plant_system,
)

__all__ = [
    "CROSS_CHECK_ATOL", "CROSS_CHECK_RESOLUTION", "CROSS_CHECK_RTOL", "DOP853_STABILITY_RADIUS",
    "FIT_ATOL", "FIT_DECAY_FACTOR", "FIT_FLOOR", "FIT_FRACTION", "FIT_MAX_K1_T", "FIT_RTOL",
    "FIT_SAMPLES", "LINEARIZE_EPS", "NORMALIZED_STATES", "OPERATING_POINTS", "RANK_RTOL",
    "RATE_FLAG_RTOL", "REFERENCE_INITIAL", "Analysis", "Controllability", "CrossCheck",
    "GainSetAnalysis", "Rates", "analyze", "analyze_gain_set", "below_guarantee", "bounded",
    "check_gain_set", "closed_loop_cartesian", "closed_loop_normalized", "controllability",
    "controller_system", "cross_check", "cross_check_paper_cases", "damp", "fit_decay_rate",
    "gain_params", "import_control", "linearize_normalized", "normalized_jacobian",
    "normalized_rhs", "plant_system", "rate_case", "rate_fit_min_steps", "rates",
    "sorted_eigenvalues", "theta_norm",
]
