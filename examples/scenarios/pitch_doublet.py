"""A scenario defined outside hsuav_torch, selected with ``scenario._target_=pitch_doublet.pitch_doublet``.

A pitch doublet about the trim in attitude mode: alpha + amplitude for ``width`` seconds from ``start``, then
alpha - amplitude for as long, then the trim; wings level, no sideslip, the trim speed held. Run it with::

    PYTHONPATH=examples/scenarios python -m hsuav_torch.run scenario._target_=pitch_doublet.pitch_doublet \\
        scenario.name=pitch_doublet +scenario.params.amplitude_deg=0.2 scenario.duration=8

The contract (hsuav_torch.sim.scenarios): a callable that takes ``scenario.params`` as keywords and returns a
``Scenario`` whose ``commands(t, trim)`` gives ``alpha_c, beta_c, mu_c`` (rad) and ``V_c`` (m/s) in attitude mode,
``gamma_c, chi_c, beta_c, V_c`` in flight-path mode. Raising ``hsuav_torch.errors.ConfigError`` names a bad value.
"""

from __future__ import annotations

import math

from hsuav_torch.errors import ConfigError
from hsuav_torch.sim.scenarios import Scenario


def pitch_doublet(amplitude_deg: float = 0.2, start: float = 1.0, width: float = 2.0) -> Scenario:
    """The doublet scenario: ``amplitude_deg`` (deg, |value| <= 0.5, what the light vehicle can trim), ``start``
    (s, >= 0) and ``width`` (s, > 0) of each half."""
    if not abs(amplitude_deg) <= 0.5:
        raise ConfigError("scenario.params.amplitude_deg", amplitude_deg, "an angle in deg with |value| <= 0.5")
    if not (start >= 0 and width > 0):
        raise ConfigError("scenario.params.width", width, "a positive duration in s (and start >= 0)")

    def commands(t: float, trim) -> dict[str, float]:
        phase = (t - start) / width
        d = amplitude_deg if 0 <= phase < 1 else -amplitude_deg if 1 <= phase < 2 else 0.0
        return {"alpha_c": trim.alpha.item() + math.radians(d), "beta_c": 0.0, "mu_c": 0.0,
                "V_c": trim.x[0, 3].item()}

    return Scenario("pitch_doublet", "attitude", f"alpha doublet +-{amplitude_deg:g} deg about trim, "
                    f"{width:g} s each half from {start:g} s", commands)
