"""The winged-cone vehicle: atmosphere, aerodynamics, propulsion, data presets, dynamics, actuators, trim."""

from .actuators import ActuatorParams, Actuators
from .aero import aero_coefficients
from .atmosphere import atmosphere
from .dynamics import INPUT_NAMES, STATE_NAMES, AeroCorrections, WingedCone
from .presets import PRESETS, VehicleParams, get_preset
from .state import ActuatorState, ControlInput, VehicleState, named, stacked
from .trim import TrimResult, trim
from .uncertainty import UncertaintySpec

__all__ = ["ActuatorParams", "Actuators", "aero_coefficients", "atmosphere", "INPUT_NAMES", "STATE_NAMES",
           "AeroCorrections", "WingedCone", "PRESETS", "VehicleParams", "get_preset", "TrimResult", "trim",
           "UncertaintySpec", "VehicleState", "ControlInput", "ActuatorState", "named", "stacked"]
