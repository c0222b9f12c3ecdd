"""Counter-based random numbers: every draw is a pure function of (seed, environment, stream, counter).

A Monte-Carlo environment must be the same vehicle whatever the batch it runs in: environment 24 of seed 7
is one vehicle, in a batch of 32, in a batch of 1 (``sim.env_ids=[24]``) or on another device. Drawing B
numbers from one sequential generator gives environment i the i-th number of a sequence whose layout
depends on B and on what else is drawn; here each number is instead a hash of its coordinates, the
scheme of counter-based generators (Salmon et al., "Parallel random numbers: as easy as 1, 2, 3", SC 2011).

The hash is Chris Wellons' ``lowbias32`` 32-bit integer mixer (github.com/skeeto/hash-prospector), applied
to the coordinates in turn. It is written with int64 tensor arithmetic in which no product overflows (the
32-bit multiplications are split into 16-bit halves), so it gives the same bits on CPU and CUDA, eagerly
and under ``torch.compile``. Uniforms have 32-bit resolution; normals come from the Box-Muller transform.
"""

from __future__ import annotations

import math
from typing import Sequence

import torch
from torch import Tensor

__all__ = ["hash32", "uniform", "normal", "environment_indices", "seed_key"]

_M32 = 0xFFFFFFFF
_M16 = 0xFFFF


def environment_indices(batch_size: int, env_ids: Sequence[int] | None = None) -> Tensor:
    """The environment index of each batch position, int64 [B]: ``env_ids``, or 0 .. B - 1 when None. With the seed,
    the key of every draw of an environment."""
    if env_ids is None:
        return torch.arange(batch_size, dtype=torch.int64)
    return torch.as_tensor(list(env_ids), dtype=torch.int64)


def seed_key(seed: int | Sequence[int]) -> int | Tensor:
    """A seed as a key of :func:`hash32`: an int, or an int64 tensor [B] of one seed per environment."""
    return int(seed) if isinstance(seed, int) else torch.as_tensor(list(seed), dtype=torch.int64)


def _mul32(x: Tensor, c: int) -> Tensor:
    """(x * c) mod 2**32 for x in [0, 2**32) (int64) and a 32-bit constant c, without int64 overflow."""
    lo, hi = c & _M16, c >> 16
    return (x * lo + (((x * hi) & _M16) << 16)) & _M32


def _mix(x: Tensor) -> Tensor:
    """lowbias32 of x in [0, 2**32) (int64 in, int64 out)."""
    x = x ^ (x >> 16)
    x = _mul32(x, 0x7FEB352D)
    x = x ^ (x >> 15)
    x = _mul32(x, 0x846CA68B)
    return x ^ (x >> 16)


def hash32(*keys: Tensor | int, start: Tensor | None = None) -> Tensor:
    """A 32-bit hash (int64 tensor in [0, 2**32)) of integer coordinates, broadcast together.

    Each key is an int or an int64 tensor of non-negative values; keys wider than 32 bits (a 64-bit seed)
    enter as their low and high halves, so distinct keys below 2**63 give independent streams. The keys are mixed
    in one after another: ``hash32(*a, *b) == hash32(*b, start=hash32(*a))``, so the hash of keys that do not change
    (a run's seed, environments and stream) is computed once and continued with those that do (time, channel)."""
    h = start
    for k in keys:
        k = torch.as_tensor(k, dtype=torch.int64) if not isinstance(k, Tensor) else k.to(torch.int64)
        for part in (k & _M32, k >> 32):
            h = _mix(part if h is None else (h ^ part) & _M32)
            h = _mix((h + 0x9E3779B9) & _M32)  # golden-ratio offset: hash(0, 0) != hash(0)
    assert h is not None, "hash32 needs at least one key"
    return h


def _unit(h: Tensor, dtype: torch.dtype) -> Tensor:
    """A 32-bit hash as a uniform number in (0, 1)."""
    return ((h.to(torch.float64) + 0.5) / 2.0**32).to(dtype)


def uniform(*keys: Tensor | int, start: Tensor | None = None, dtype: torch.dtype = torch.float64) -> Tensor:
    """Uniform numbers in (0, 1) as a function of ``keys`` (see :func:`hash32`, also for ``start``); shape: the
    keys' broadcast."""
    return _unit(hash32(*keys, start=start), dtype)


def normal(*keys: Tensor | int, start: Tensor | None = None, dtype: torch.dtype = torch.float64) -> Tensor:
    """Standard normal numbers as a function of ``keys`` (and ``start``, see :func:`hash32`): Box-Muller of two
    uniforms drawn at the keys extended by 0 and 1 (the keys' hash computed once for both)."""
    h = hash32(*keys, start=start)
    u1, u2 = _unit(hash32(0, start=h), torch.float64), _unit(hash32(1, start=h), torch.float64)
    return (torch.sqrt(-2.0 * torch.log(u1)) * torch.cos(2.0 * math.pi * u2)).to(dtype)
