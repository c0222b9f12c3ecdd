"""Neural approximators tuned by adaptive laws: a registry from config names to classes."""

from __future__ import annotations

from ..errors import ConfigError
from .base import APPROXIMATOR_PARAMETERS, Approximator
from .bias import AdaptiveBias
from .mlp import MLP
from .rbf import RBF
from .rbf_full import FullyTunedRBF
from .zero import Zero

__all__ = ["Approximator", "APPROXIMATOR_PARAMETERS", "RBF", "FullyTunedRBF", "MLP", "AdaptiveBias", "Zero", "APPROXIMATORS", "get_approximator"]

APPROXIMATORS: dict[str, type[Approximator]] = {
    "rbf": RBF,
    "rbf_full": FullyTunedRBF,
    "mlp": MLP,
    "bias": AdaptiveBias,
    "none": Zero,
}


def get_approximator(name: str) -> type[Approximator]:
    """The approximator class registered as ``name`` ("rbf", "rbf_full", "mlp", "bias", "none")."""
    try:
        return APPROXIMATORS[name]
    except KeyError:
        raise ConfigError("approximator.kind", name, f"one of {sorted(APPROXIMATORS)}") from None
