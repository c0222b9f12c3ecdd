"""Result of a simulation: named, time-stamped signals decimated to the logging rate, and metrics."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Callable, Iterator, Mapping, Sequence

import torch
from torch import Tensor

from ..vehicle.dynamics import INPUT_NAMES, STATE_NAMES

__all__ = ["SimResult", "SignalRecorder", "Sample", "Layout", "signal_units", "columns_of", "split"]

_STATE_UNITS = dict(zip(STATE_NAMES, ("m", "m", "m", "m/s", "rad", "rad", "rad", "rad", "rad", "rad/s", "rad/s",
                                      "rad/s")))
_INPUT_UNITS = dict(zip(INPUT_NAMES, ("rad", "rad", "rad", "-")))
# Units of a signal's components by signal name; N_i and the robust terms have the units of z_i per second.
_SIGNAL_UNITS = {"x2c": "rad", "x2d": "rad", "z2": "rad", "x1c": "rad", "ref1": "rad", "z1": "rad",
                 "x3d": "rad/s", "z3": "rad/s", "N1": "rad/s", "N2": "rad/s", "r2": "rad/s",
                 "N3": "rad/s^2", "v3": "rad/s^2", "lyapunov": "-", "Delta2": "rad/s", "Delta3": "rad/s^2"}


def signal_units(name: str, components: tuple[str, ...]) -> list[str]:
    """The unit of each component of the logged signal ``name`` (adapted weights and their norms: "-")."""
    if name == "x":
        return [_STATE_UNITS[c] for c in components]
    if name in ("u", "u_cmd"):
        return [_INPUT_UNITS[c] for c in components]
    return [_SIGNAL_UNITS.get(name, "-")] * len(components)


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


Layout = Mapping[str, tuple[str, ...]]  # signal name -> component names, in column order


class SignalRecorder:
    """Collects decimated samples of named signals during a run, preallocated for ``n_samples``.

    A sample is a few blocks, each a tensor [N, n] whose columns are named signals (its layout: name -> component
    names, in column order; N the batch, or the grid's points for per-point signals), stored with one copy per
    block. :meth:`result` gives every signal as a view [T, N, k] of its block's buffer."""

    def __init__(self, n_samples: int) -> None:
        self.n_samples, self.count = n_samples, 0
        self.time = torch.empty(n_samples, dtype=torch.float64)
        self.buffers: list[Tensor] = []
        self.layouts: list[Layout] = []

    def record(self, t: float, *blocks: tuple[Tensor, Layout]) -> None:
        """Store one sample: ``blocks`` of (tensor [N, n], layout), the same layouts at every sample."""
        if self.count >= self.n_samples:
            return
        i = self.count
        if not self.buffers:
            for value, layout in blocks:
                if value.shape[1] != sum(len(c) for c in layout.values()):
                    raise ValueError(f"a block of {value.shape[1]} columns for a layout of "
                                     f"{sum(len(c) for c in layout.values())}: {list(layout)}")
                self.buffers.append(torch.empty((self.n_samples, *value.shape), dtype=value.dtype, device="cpu"))
                self.layouts.append(dict(layout))
        self.time[i] = t
        for buffer, (value, _) in zip(self.buffers, blocks):
            buffer[i].copy_(value)
        self.count += 1

    def result(self, **kwargs) -> SimResult:
        """A :class:`SimResult` of what was recorded so far."""
        n = self.count
        signals, components = {}, {}
        for buffer, layout in zip(self.buffers, self.layouts):
            for name, (start, stop) in columns_of(layout).items():
                signals[name], components[name] = buffer[:n, :, start:stop], layout[name]
        return SimResult(time=self.time[:n].clone(), signals=signals, components=components, **kwargs)


def columns_of(layout: Layout) -> dict[str, tuple[int, int]]:
    """Each signal's columns (start, stop) in a block of ``layout``."""
    out, start = {}, 0
    for name, comps in layout.items():
        out[name] = (start, start + len(comps))
        start += len(comps)
    return out


def split(block: Tensor, layout: Layout) -> dict[str, tuple[Tensor, tuple[str, ...]]]:
    """The signals of ``block`` [N, n]: name -> (view [N, k], component names)."""
    return {name: (block[:, a:b], layout[name]) for name, (a, b) in columns_of(layout).items()}


class Sample(Mapping):
    """One logged sample as a run records it: ``blocks``, each (tensor [N, n], layout), and, as a read-only mapping,
    its signals name -> (view [N, k], component names), in the blocks' column order. The views are made when a
    signal is first read, so that a consumer that reads whole blocks (the TensorBoard logger: environment 0's row
    of each) makes none."""

    def __init__(self, blocks: Sequence[tuple[Tensor, Layout]]) -> None:
        self.blocks = tuple(blocks)
        self._signals: dict[str, tuple[Tensor, tuple[str, ...]]] | None = None

    def _split(self) -> dict[str, tuple[Tensor, tuple[str, ...]]]:
        if self._signals is None:
            self._signals = {name: signal for block in self.blocks for name, signal in split(*block).items()}
        return self._signals

    def __getitem__(self, name: str) -> tuple[Tensor, tuple[str, ...]]:
        return self._split()[name]

    def __iter__(self) -> Iterator[str]:
        return (name for _, layout in self.blocks for name in layout)

    def __len__(self) -> int:
        return sum(len(layout) for _, layout in self.blocks)

    def rows(self, index: Callable[[int], Any]) -> "Sample":
        """The sample of the rows ``index(N)`` of each block of N rows (e.g. one grid point's)."""
        return Sample([(value[index(value.shape[0])], layout) for value, layout in self.blocks])
