"""Vectors as their columns [B] and small matrices as their entries [B], row by row.

The controller computes every vector of a period as its columns and b1, b1^-1 and b2 as their entries, so that each
operation is elementwise over the batch (a compiled period fuses them into few loops over B; no [B, 3] buffer is read
back with stride 3). Named states (:mod:`hsuav_torch.vehicle.state`) are sequences of columns too.
"""

from __future__ import annotations

from typing import Callable, Sequence, TypeVar

import torch
from torch import Tensor

__all__ = ["columns", "map_columns", "stack_rows", "State"]

State = TypeVar("State", Tensor, tuple)  # a signal [B, n], or the tuple of its n columns [B]


def columns(x: Tensor | Sequence[Tensor]) -> tuple[Tensor, ...]:
    """The n columns [B] of ``x`` [B, n], or ``x`` itself (as a tuple) when it is already a sequence of columns."""
    return x.unbind(-1) if isinstance(x, Tensor) else tuple(x)


def map_columns(fn: Callable[..., Tensor], *states: State) -> State:
    """``fn`` applied to tensors, or entry by entry to tuples of tensors (states given as their columns; a named
    state keeps its type)."""
    if isinstance(states[0], Tensor):
        return fn(*states)
    out = tuple(fn(*entries) for entries in zip(*states))
    return type(states[0])(*out) if hasattr(states[0], "_fields") else out


def stack_rows(m: Sequence[Sequence[Tensor]]) -> Tensor:
    """The batch of matrices [B, n, k] whose entries [B] are ``m[i][j]``: the inverse of :func:`rows`."""
    return torch.stack([torch.stack(tuple(r), -1) for r in m], -2)
