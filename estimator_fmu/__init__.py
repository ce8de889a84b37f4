"""estimator_fmu — latent-space ensemble Kalman filtering and observability (paper §2.3, App. B).

Public API::

    from estimator_fmu import EnKF, Variant, Perturbations, HMM, Dynamics, Observation,
        InitialEnsemble, Covariance

See ``estimator_fmu/README.md`` and :func:`estimator_fmu.examples.pressure_only_example`.
Imports only numpy, scipy, torch and casadi (ARCHITECTURE.md).
"""

from .errors import (
    ConfigError,
    CycleError,
    EstimatorError,
    NonFiniteEnsembleError,
    NonFiniteObservationError,
    ShapeError,
    SingularInnovationError,
)
from .filters import EnKF, FilterResult, Inflation, Perturbations, Variant
from .models import HMM, Covariance, Dynamics, InitialEnsemble, Observation

__all__ = [
    "HMM", "ConfigError", "Covariance", "CycleError", "Dynamics", "EnKF", "EstimatorError",
    "FilterResult", "Inflation", "InitialEnsemble", "NonFiniteEnsembleError", "NonFiniteObservationError",
    "Observation", "Perturbations", "ShapeError", "SingularInnovationError", "Variant",
]
