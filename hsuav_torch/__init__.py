"""hsuav_torch: neural-network adaptive flight control of the winged-cone hypersonic vehicle in PyTorch.

The public surface: the plant (:func:`atmosphere`, :func:`aero_coefficients`, :class:`WingedCone`,
:func:`trim`, :func:`linearize`), its data (:class:`VehicleParams`, :class:`UncertaintySpec`, :class:`ActuatorParams`,
:class:`AeroCorrections`), its named states (:class:`VehicleState`, :class:`ControlInput`,
:class:`ActuatorState`, :func:`named`, :func:`stacked`), the approximators (:class:`RBF`, :class:`FullyTunedRBF`, :class:`MLP`,
:class:`AdaptiveBias`, :class:`MinLearning`, :class:`Chebyshev`, :class:`Fuzzy`, :class:`Deep`, :class:`ConcurrentRBF`,
:class:`Zero`), the closed loop (:func:`simulate`, :class:`ExperimentConfig`, :class:`SimResult`)
and the errors.
"""

from .analysis import linearize  # A, B, C, D at a trim; python-control only on LinearModel.to_control()
from .approximators import (MLP, RBF, AdaptiveBias, Chebyshev, ConcurrentRBF, Deep, FullyTunedRBF, Fuzzy, MinLearning,
                            Zero)
from .experiment.config import ExperimentConfig
from .errors import (ArgumentError, ConfigError, DivergenceError, EnvelopeError, HsuavError, LinearizationError,
                     MissingDependencyError, TrimError)
from .experiment.simulation import simulate
from .sim.result import SimResult
from .vehicle import (ActuatorParams, ActuatorState, AeroCorrections, ControlInput, TrimResult, UncertaintySpec,
                      VehicleParams, VehicleState, WingedCone, aero_coefficients, atmosphere, named, stacked, trim)

__version__ = "0.1.0"

__all__ = [
    "atmosphere", "aero_coefficients", "WingedCone", "trim", "TrimResult", "linearize", "VehicleParams",
    "VehicleState", "ControlInput", "ActuatorState", "named", "stacked",
    "UncertaintySpec", "ActuatorParams", "AeroCorrections", "simulate", "SimResult", "ExperimentConfig",
    "RBF", "FullyTunedRBF", "MLP", "AdaptiveBias", "MinLearning", "Chebyshev", "Fuzzy", "Deep", "ConcurrentRBF", "Zero",
    "HsuavError", "ConfigError", "ArgumentError", "TrimError", "DivergenceError", "EnvelopeError", "LinearizationError",
    "MissingDependencyError",
]
