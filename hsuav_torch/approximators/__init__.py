"""Neural approximators tuned by adaptive laws: a registry from config names to classes."""

from __future__ import annotations

from ..errors import ConfigError
from .base import APPROXIMATOR_PARAMETERS, Approximator
from .bias import AdaptiveBias
from .chebyshev import Chebyshev
from .concurrent import ConcurrentRBF
from .deep import Deep
from .fuzzy import Fuzzy
from .linear import LinearInWeights
from .min_learning import MinLearning
from .mlp import MLP
from .rbf import RBF
from .rbf_full import FullyTunedRBF
from .zero import Zero

__all__ = ["Approximator", "LinearInWeights", "APPROXIMATOR_PARAMETERS", "RBF", "FullyTunedRBF", "MLP", "AdaptiveBias", "Zero",
           "MinLearning", "Chebyshev", "Fuzzy", "Deep", "ConcurrentRBF", "APPROXIMATORS", "get_approximator"]

APPROXIMATORS: dict[str, type[Approximator]] = {
    "rbf": RBF,
    "rbf_full": FullyTunedRBF,
    "mlp": MLP,
    "bias": AdaptiveBias,
    "none": Zero,
    "min_learning": MinLearning,
    "chebyshev": Chebyshev,
    "fuzzy": Fuzzy,
    "deep": Deep,
    "concurrent": ConcurrentRBF,
}


def get_approximator(name: str) -> type[Approximator]:
    """The approximator class registered as ``name`` (a key of :data:`APPROXIMATORS`: "rbf", "rbf_full", "mlp",
    "bias", "none", "min_learning", "chebyshev", "fuzzy", "deep", "concurrent")."""
    try:
        return APPROXIMATORS[name]
    except KeyError:
        raise ConfigError("approximator.kind", name, f"one of {sorted(APPROXIMATORS)}") from None
