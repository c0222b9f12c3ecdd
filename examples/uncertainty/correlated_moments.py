"""An uncertainty family defined outside hsuav_torch, selected with
``uncertainty._target_=correlated_moments.CorrelatedMoments``.

The pitching-moment groups drawn together: a vehicle whose basic pitching moment is off is likely to have its
control moment off in the direction that makes it harder to fly (a less stable airframe with less elevon power),
with correlation ``rho``. Every other multiplier and every structured error is drawn as in the package. Run it with::

    PYTHONPATH=examples/uncertainty python -m hsuav_torch.run uncertainty=moderate \\
        uncertainty._target_=correlated_moments.CorrelatedMoments +uncertainty.params.rho=0.8 sim.batch_size=32

The contract (hsuav_torch.vehicle.uncertainty.UncertaintySpec): a subclass built with the uncertainty group's keys
(ranges, distribution, overrides, errors) and ``uncertainty.params``, whose ``draw_multipliers`` and
``draw_errors`` return a tensor [B] per name, each a function of (seed, environment index) alone (here a transform
of the package's own draws), so that a vehicle is the same in any batch.
"""

from __future__ import annotations

import math

import torch
from torch import Tensor

from hsuav_torch.errors import ConfigError
from hsuav_torch.vehicle.uncertainty import UncertaintySpec


class CorrelatedMoments(UncertaintySpec):
    """Cm_control's deviation correlated with Cm_basic's: xi_c <- -rho xi_b + sqrt(1 - rho^2) xi_c, with xi the
    normalised deviations (m - 1) / range of the package's draws (rho in [-1, 1]; 0: the package's family)."""

    def __init__(self, rho: float = 0.5, **spec) -> None:
        super().__init__(**spec)
        if not (isinstance(rho, (int, float)) and -1.0 <= rho <= 1.0):
            raise ConfigError("uncertainty.params.rho", rho, "a correlation in [-1, 1]")
        self.rho = float(rho)

    def draw_multipliers(self, batch_size: int, seed, device=None, dtype: torch.dtype = torch.float64,
                         env_ids=None) -> dict[str, Tensor]:
        m = super().draw_multipliers(batch_size, seed, device, dtype, env_ids)
        r = self.expanded()
        rb, rc = r["Cm_basic"], r["Cm_control"]
        if rb > 0 and rc > 0:
            xb, xc = (m["Cm_basic"] - 1) / rb, (m["Cm_control"] - 1) / rc
            m["Cm_control"] = 1 + rc * (-self.rho * xb + math.sqrt(1 - self.rho**2) * xc)
        return m
