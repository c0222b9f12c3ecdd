"""Engine model: thrust T = qbar S C_T(phi) along body x through the c.g.

C_T(phi) is the Wang-Stengel Mach-15 fit (winged_cone_data.md s. 5a, attributed to Marrison &
Stengel 1998 / Wang & Stengel 2000; constants identical in >= 5 public codes [C]):
C_T = 0.02576 phi for phi < 1, 0.0224 + 0.00336 phi for phi >= 1, with phi the fuel equivalence ratio.
S1 Fig. 34p (Mach 15) gives C_T S ~ 70 ft^2 at phi = 1 against 92.8 ft^2 from the fit [F].
"""

from __future__ import annotations

import torch
from torch import Tensor

__all__ = ["thrust_coefficient"]


def thrust_coefficient(phi: Tensor) -> Tensor:
    """Wang-Stengel thrust coefficient C_T(phi) (dimensionless, on S_ref); phi: Tensor, any shape."""
    return torch.where(phi < 1.0, 0.02576 * phi, 0.0224 + 0.00336 * phi)
