"""Linear analysis of the winged-cone: linearisation by autodiff, the modes, reports over uncertainty and sweeps.

:func:`linearize` gives A, B, C, D per environment at a trim (``torch.func.jacfwd``); :meth:`LinearModel.to_control`
exports one to python-control (the optional extra ``pip install -e .[analysis]``; nothing else here needs it);
:func:`modes` classifies the eigenvalues into short period, phugoid, height mode, Dutch roll, roll subsidence and
spiral; :mod:`.report` writes the tables, :mod:`.plots` the figures (imported on demand: it loads matplotlib).
The CLI is ``python -m hsuav_torch.analyze`` (docs/analysis.md).
:func:`linearize_closed_loop` linearises one controller period of the closed loop (controller, filters, actuators,
plant; weights frozen or approximators off) at the trim, :func:`loop_margins` gives the loop-at-a-time margins at
the actuator inputs (``hsuav-analyze report=closed_loop``).
:func:`closed_loop_gradient` differentiates a closed-loop cost with respect to the gains by autograd through the
simulation and :func:`tune_gains` tunes them with it (``python -m hsuav_torch.analysis.tune_gradients``,
docs/gradients.md).
"""

from .linearize import (NEUTRAL_STATES, OUTPUTS, LinearizationError, LinearModel, MissingDependencyError,
                        import_control, linearize)
from .closed_loop_linear import (ClosedLoopLinear, Margins, linearize_closed_loop, loop_margins, margins_sweep,
                                 step_response_check)
from .gradients import (GradientResult, TuningResult, closed_loop_gradient, evaluate_gains,
                        parameter_keys, per_env_cost, tune_gains)
from .modes import MODES, REDUCED_STATES, ModeSet, ModeSpec, Root, modes
from .report import (SWEEP_VARIABLES, SweepPoint, approximation_table, approximations, mode_summary, mode_table,
                     spread_table, sweep_modes, sweep_table)

__all__ = ["linearize", "LinearModel", "OUTPUTS", "NEUTRAL_STATES", "LinearizationError", "MissingDependencyError",
           "import_control", "modes", "MODES", "ModeSpec", "ModeSet", "Root", "REDUCED_STATES", "SWEEP_VARIABLES",
           "SweepPoint", "sweep_modes", "mode_table", "spread_table", "sweep_table", "approximations",
           "approximation_table", "mode_summary", "linearize_closed_loop", "ClosedLoopLinear", "Margins", "loop_margins",
           "margins_sweep", "step_response_check", "closed_loop_gradient", "GradientResult", "per_env_cost",
           "parameter_keys", "tune_gains", "TuningResult", "evaluate_gains"]
