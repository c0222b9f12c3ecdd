"""hsuav_torch: neural-network adaptive flight control of the winged-cone hypersonic vehicle in PyTorch.

The public surface: the plant (:func:`atmosphere`, :func:`aero_coefficients`, :class:`WingedCone`,
:func:`trim`), its data (:class:`VehicleParams`, :class:`UncertaintySpec`, :class:`ActuatorParams`,
:class:`AeroCorrections`) and the errors.
"""

from .errors import ConfigError, DivergenceError, EnvelopeError, HsuavError, TrimError
from .vehicle import (ActuatorParams, AeroCorrections, TrimResult, UncertaintySpec, VehicleParams,
                      WingedCone, aero_coefficients, atmosphere, trim)

__version__ = "0.1.0"

__all__ = [
    "atmosphere", "aero_coefficients", "WingedCone", "trim", "TrimResult", "VehicleParams",
    "UncertaintySpec", "ActuatorParams", "AeroCorrections",
    "HsuavError", "ConfigError", "TrimError", "DivergenceError", "EnvelopeError",
]
