"""Result of a simulation: named, time-stamped signals decimated to the logging rate, and metrics."""

from __future__ import annotations

from dataclasses import dataclass, field

import torch
from torch import Tensor

__all__ = ["SimResult", "SignalRecorder"]


@dataclass
class SimResult:
    """Signals and metrics of a batched run.

    Attributes
    ----------
    time : Tensor [T], s, the logged instants.
    signals : dict of str to Tensor [T, B, ...], SI units and rad (names list their components in
        ``components``).
    components : dict of str to tuple of str, the component names of each signal's last dimension.
    metrics : dict, per-environment summary metrics (Tensors [B]) and scalars.
    partial : bool, True when the run stopped early (divergence, interruption).
    info : dict, free-form run information (wall time, env-steps, reasons).
    """

    time: Tensor
    signals: dict[str, Tensor]
    components: dict[str, tuple[str, ...]] = field(default_factory=dict)
    metrics: dict = field(default_factory=dict)
    partial: bool = False
    info: dict = field(default_factory=dict)

    def signal(self, name: str, component: str | None = None) -> Tensor:
        """Signal ``name`` [T, B, n], or one component of it [T, B]."""
        s = self.signals[name]
        if component is None:
            return s
        return s[..., self.components[name].index(component)]


class SignalRecorder:
    """Collects decimated samples of named signals during a run, preallocated for ``n_samples``."""

    def __init__(self, n_samples: int) -> None:
        self.n_samples, self.count = n_samples, 0
        self.time = torch.empty(n_samples, dtype=torch.float64)
        self.buffers: dict[str, Tensor] = {}
        self.components: dict[str, tuple[str, ...]] = {}

    def record(self, t: float, **signals: tuple[Tensor, tuple[str, ...]]) -> None:
        """Store one sample; each keyword is ``name=(tensor [B, n], component_names)``."""
        if self.count >= self.n_samples:
            return
        i = self.count
        self.time[i] = t
        for name, (value, comps) in signals.items():
            if name not in self.buffers:
                self.buffers[name] = torch.empty((self.n_samples, *value.shape), dtype=value.dtype, device="cpu")
                self.components[name] = comps
            self.buffers[name][i].copy_(value)
        self.count += 1

    def result(self, **kwargs) -> SimResult:
        """A :class:`SimResult` of what was recorded so far."""
        n = self.count
        return SimResult(time=self.time[:n].clone(), signals={k: v[:n] for k, v in self.buffers.items()},
                         components=dict(self.components), **kwargs)
