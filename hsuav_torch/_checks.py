"""Argument checks of the public entry points.

Only the boundary calls these: the closed loop, the fast path and trim's Newton iterations call the unchecked
internals (for the plant: its methods with the state and input given as columns), so they pay for no check and
never synchronise with the device for one.
"""

from __future__ import annotations

import math
import numbers
from typing import Callable, Sequence

import torch
from torch import Tensor

from .errors import ArgumentError, ConfigError

__all__ = ["FLOAT_DTYPES", "describe", "is_real", "is_integer", "float_dtype", "device", "signal", "finite",
           "batch", "real_tensor", "batch_parameter", "Parameter", "seeds", "Seed"]

Parameter = float | Tensor  # a number a run may vary: one value for every environment, or a tensor [B] of values
Seed = int | Sequence[int]  # one seed for every environment, or one per environment (a grid over seeds)

FLOAT_DTYPES = (torch.float32, torch.float64)


def describe(value: object) -> str:
    """A short description of ``value`` for an error message: a tensor's shape, dtype and device, else its repr."""
    if isinstance(value, Tensor):
        return f"a tensor of shape {tuple(value.shape)}, {value.dtype}, on {value.device}"
    if hasattr(value, "shape"):
        return f"{type(value).__name__} of shape {tuple(value.shape)}"
    text = repr(value)
    return text if len(text) <= 80 else f"an object of type {type(value).__name__}"


def is_real(value: object, valid: Callable[[float], bool] = lambda v: True) -> bool:
    """Whether ``value`` is a finite real number (not a bool, not a tensor) for which ``valid`` holds."""
    return (isinstance(value, numbers.Real) and not isinstance(value, bool) and math.isfinite(value)
            and valid(float(value)))


def is_integer(value: object, low: int, high: float = math.inf) -> bool:
    """Whether ``value`` is an integer (not a bool) in [low, high)."""
    return isinstance(value, numbers.Integral) and not isinstance(value, bool) and low <= value < high


def float_dtype(key: str, dtype: object) -> torch.dtype:
    """``dtype`` if it is float32 or float64, the precisions the models support, else :class:`ConfigError`."""
    if dtype not in FLOAT_DTYPES:
        raise ConfigError(key, dtype, "torch.float32 or torch.float64 (float16 overflows at 65504, below the "
                                      "plant's forces of ~1e6 N; bfloat16 keeps 3 significant digits)")
    return dtype


def device(key: str, value: object) -> torch.device:
    """``value`` (a torch.device, a string such as ``"cuda:0"``, or None for the CPU) as a torch.device."""
    try:
        return torch.device(value or "cpu")
    except (RuntimeError, TypeError):
        raise ConfigError(key, value, "a torch.device, a device string ('cpu', 'cuda', 'cuda:N') or None") from None


def signal(name: str, value: object, columns: Sequence[str] | None, dtype: torch.dtype, dev: torch.device,
           sequence_ok: bool = True) -> int:
    """Check a state or input argument and return its batch size N.

    ``value`` must be a tensor [N, len(columns)] (or [N] when ``columns`` is None), or where ``sequence_ok`` the
    sequence of its columns [N], of ``dtype`` on ``dev``, with finite entries (:func:`finite`: a host
    synchronisation). Raises :class:`ArgumentError` naming ``name``.
    """
    form = f"[B, {len(columns)}] ({', '.join(columns)})" if columns is not None else "[B]"
    expected = f"a tensor {form} of {dtype} on {dev}"
    if sequence_ok and columns is not None and isinstance(value, (tuple, list)):
        if len(value) != len(columns) or not all(isinstance(c, Tensor) and c.dim() == 1 for c in value):
            raise ArgumentError(name, f"a {type(value).__name__} of {len(value)} items", f"{expected}, or its "
                                f"{len(columns)} columns [B]")
        if len({c.shape for c in value}) > 1:
            raise ArgumentError(name, f"columns of shapes {[tuple(c.shape) for c in value]}", f"{expected}, or its "
                                f"{len(columns)} columns [B]")
        value = torch.stack(tuple(value), -1)
    if not isinstance(value, Tensor) or value.dim() != (1 if columns is None else 2) or \
            (columns is not None and value.shape[-1] != len(columns)) or value.dtype != dtype or \
            value.device.type != dev.type or (dev.index is not None and value.device.index != dev.index):
        raise ArgumentError(name, describe(value), expected)
    finite(name, value, columns)
    return value.shape[0]


def finite(name: str, value: Tensor, columns: Sequence[str] | None = None) -> None:
    """Raise :class:`ArgumentError` if ``value`` [N, ...] holds NaN or inf, naming the first environment (row) and
    column. A host synchronisation: for the boundary only."""
    bad = ~torch.isfinite(value)
    if bool(bad.any()):
        index = tuple(int(i) for i in torch.nonzero(bad)[0])
        v = float(value[index])
        kind = "NaN" if math.isnan(v) else ("inf" if v > 0 else "-inf")
        if value.dim() == 0:
            where = ""
        elif value.dim() == 2 and columns is not None:
            where = f" in environment {index[0]} ({columns[index[1]]})"
        else:
            where = f" at index {index[0] if len(index) == 1 else index}"
        raise ArgumentError(name, f"{kind}{where}", "finite values")


def batch(sizes: dict[str, int], batch_size: int, exact: bool = False) -> None:
    """Check that the batch sizes N of the named arguments broadcast with a plant of ``batch_size`` environments:
    every N is 1 or one common size, which a plant of more than one environment fixes to its own; ``exact``: every
    N is 1 or ``batch_size`` (results are accumulated into the plant's per-environment counters)."""
    got = ", ".join(f"{k}: {n}" for k, n in sizes.items())
    if exact or batch_size != 1:
        bad = [k for k, n in sizes.items() if n not in (1, batch_size)]
        if bad:
            raise ArgumentError(", ".join(bad), f"batch sizes {got}",
                                f"batch sizes 1 or B = {batch_size} (the plant's environments)")
    elif len({n for n in sizes.values() if n != 1}) > 1:
        raise ArgumentError(", ".join(k for k, n in sizes.items() if n != 1), f"batch sizes {got}",
                            "batch sizes that are 1 or one common size")


def real_tensor(name: str, value: object, expected: str, dtype: torch.dtype | None = None) -> Tensor:
    """``value`` as a tensor of a real dtype (a non-tensor converted by ``torch.as_tensor`` in ``dtype``), else
    :class:`ArgumentError` naming ``name``: bools, complex numbers and what ``torch.as_tensor`` refuses."""
    try:
        t = value if isinstance(value, Tensor) else torch.as_tensor(value, dtype=dtype)
    except (TypeError, ValueError, RuntimeError):
        raise ArgumentError(name, describe(value), expected) from None
    if isinstance(value, bool) or t.dtype == torch.bool or t.is_complex():
        raise ArgumentError(name, describe(value), expected)
    return t


def batch_parameter(key: str, value: object, batch_size: int, dtype: torch.dtype, device: torch.device,
                    zero_ok: bool = False) -> Tensor:
    """A number a run may vary, as a tensor [B] on ``device`` with ``dtype``: ``value`` is a real number (every
    environment) or a tensor of shape [] or [B] (one value per environment, e.g. the points of a parameter grid).

    Parameters live in tensors, not Python floats, so that a compiled controller period reads them as inputs and one
    graph serves every value. Raises :class:`ConfigError` naming ``key`` (and the first offending environment) when
    a value is not finite, or not > 0 (>= 0 where ``zero_ok``)."""
    valid = (lambda g: g >= 0) if zero_ok else (lambda g: g > 0)
    expected = "a finite number >= 0" if zero_ok else "a positive finite number"
    if isinstance(value, Tensor):
        if value.dim() > 1 or value.dim() == 1 and value.shape[0] not in (1, batch_size) or not (
                value.dtype.is_floating_point or value.dtype in (torch.int32, torch.int64)):
            raise ConfigError(key, describe(value), f"{expected}: a real tensor of shape [] or [{batch_size}]")
        host = value.detach().to("cpu", torch.float64).reshape(-1)
        bad = [i for i, v in enumerate(host.tolist()) if not (math.isfinite(v) and valid(v))]
        if bad:
            where = f" (environment {bad[0]})" if host.numel() > 1 else ""
            raise ConfigError(key, float(host[bad[0]]), f"{expected}{where}")
        return value.detach().to(device=device, dtype=dtype).reshape(-1).expand(batch_size).contiguous()
    if not is_real(value, valid):
        raise ConfigError(key, value, expected)
    return torch.full((batch_size,), float(value), dtype=dtype, device=device)


def seeds(key: str, seed: object, batch_size: int, high: int = 2**63) -> int | list[int]:
    """``seed`` checked: an integer in [0, high) for every environment, or a sequence (or int64 tensor) of B of them,
    one per environment, returned as a list. Raises :class:`ConfigError` naming ``key``."""
    if is_integer(seed, 0, high):
        return int(seed)
    values = seed.tolist() if isinstance(seed, Tensor) else seed
    if isinstance(values, Sequence) and not isinstance(values, (str, bytes)) and len(values) == batch_size \
            and all(is_integer(v, 0, high) for v in values):
        return [int(v) for v in values]
    bound = f"2**{high.bit_length() - 1}" if high & (high - 1) == 0 else str(high)
    raise ConfigError(key, seed if is_integer(seed, -2**63) else describe(seed),
                      f"an integer in [0, {bound}), or {batch_size} of them (one per environment)")
