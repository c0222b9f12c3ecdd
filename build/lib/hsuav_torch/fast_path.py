"""The ``sim.compile`` fast path: how a controller period (controller, adaptation, plant RK4) is compiled.

:func:`compile_step` is ``torch.compile`` with static shapes (one graph per batch size and dtype) and, on
CPU at large batch sizes, inductor's vectorisation forced on. Inductor's heuristic otherwise falls
back to scalar C++ loops for any fused kernel with 35 or more strided loads, which every fused step
of this package has (the state is [B, n], so a component is read with stride n); forcing it roughly
halves the plant step at B = 4096 (docs/performance.md). Sums over the small trailing dimensions of
the controller (3 axes, 8 hidden units) are written out as additions when compiling (:func:`small_sum`):
as reductions inductor may parallelise them over the short dimension, one thread barrier per
environment, which cost 15 ms per controller step at B = 4096.
"""

from __future__ import annotations

import functools
import operator
from typing import Callable, Iterable, Sequence, TypeVar

import torch
from torch import Tensor

__all__ = ["compile_step", "steady_loop", "INDUCTOR_OPTIONS", "SMALL_BATCH", "SMALL_BATCH_OPTIONS", "small_sum",
           "add_all", "compiling_columns", "batch_last", "columns", "map_columns", "stack_rows", "rows", "State"]

F = TypeVar("F", bound=Callable)
State = TypeVar("State", Tensor, tuple)  # a signal [B, n], or the tuple of its n columns [B] (columns)

# Large batches: inductor's vectorisation forced on, over all cores. Small batches: its defaults (scalar
# code where vectors would be mostly masked tails) on one thread (at B = 1 the OpenMP barrier between
# fused loops costs more than the loops), and the per-call cost of the graph's ~250 small buffers cut:
# the C++ wrapper instead of Python allocating them, one pool allocation instead of one malloc each
# (memory_planning), cats computed elementwise instead of as ~320 aliasing views of their output
# (force_pointwise_cat; at B >= 256 it makes a 9 MB C++ kernel that takes many minutes to compile), and
# no second per-call check of the ~70 input layouts (size_asserts; dynamo's tensor guards check them).
# Measured in benchmarks/closed_loop_throughput.py and docs/performance.md.
INDUCTOR_OPTIONS = {"cpp.enable_tiling_heuristics": False}
SMALL_BATCH_OPTIONS = {"cpp.threads": 1, "cpp_wrapper": True, "memory_planning": True, "force_pointwise_cat": True,
                       "size_asserts": False}
SMALL_BATCH = 256


def compile_step(fn: F, batch_size: int) -> F:
    """``fn`` compiled for the fast path (compiled on its first call; one graph per batch size and dtype)."""
    options = SMALL_BATCH_OPTIONS if batch_size < SMALL_BATCH else INDUCTOR_OPTIONS
    return torch.compile(fn, dynamic=False, options=options)


def steady_loop(enabled: bool = True):
    """Context for the time loop of one run of a compiled step, entered after its first (compiling) call: dynamo
    then skips its guard checks (``skip_guard_eval_unsafe``; ~0.06 ms of the ~0.35 ms step at B = 1). Only the
    tensor-match guards (shape, strides, dtype and device of each tensor the graph reads) still run, so a change of
    any other value the guards would have caught goes unnoticed: anything the step reads that may change during a
    run must be a tensor argument or attribute.

    Safe here because within one run nothing the compiled period reads changes type or value between periods:
    shapes, dtypes, configuration floats, the approximator and fault switches are fixed when the run is built,
    and the tensors it reads (state, weights, filter states, fault tensors) are passed in afresh at every call.
    The first call compiles with the full guards, and a second run builds new objects and new guards.
    """
    return torch.compiler.set_stance("default", skip_guard_eval_unsafe=enabled)


def compiling_columns(batch_size: int) -> bool:
    """Whether to trace the per-entry ([B] column) formulations: under ``torch.compile`` at ``SMALL_BATCH`` or more,
    where a column fills the vector registers. Below it every column is one more few-element buffer of the graph,
    and buffers are what a small-batch period's time goes into (docs/performance.md)."""
    return batch_size >= SMALL_BATCH and torch.compiler.is_compiling()


def columns(x: Tensor | Sequence[Tensor]) -> tuple[Tensor, ...]:
    """The n columns [B] of ``x`` [B, n], or ``x`` itself (as a tuple) when it is already a sequence of columns.

    Functions of the plant and the controller take a state either way: eager callers pass tensors, the column
    formulations (:func:`compiling_columns`) pass the columns, which a compiled graph then never stacks."""
    return x.unbind(-1) if isinstance(x, Tensor) else tuple(x)


def map_columns(fn: Callable[..., Tensor], *states: State) -> State:
    """``fn`` applied to tensors, or entry by entry to tuples of tensors (states given as their columns)."""
    if isinstance(states[0], Tensor):
        return fn(*states)
    return tuple(fn(*entries) for entries in zip(*states))


def rows(m: Tensor) -> tuple[tuple[Tensor, ...], ...]:
    """The entries [B] of a batch of small matrices ``m`` [B, n, k], row by row: ``rows(m)[i][j] = m[:, i, j]``."""
    return tuple(r.unbind(-1) for r in m.unbind(-2))


def stack_rows(m: Sequence[Sequence[Tensor]]) -> Tensor:
    """The batch of matrices [B, n, k] whose entries [B] are ``m[i][j]``: the inverse of :func:`rows`."""
    return torch.stack([torch.stack(tuple(r), -1) for r in m], -2)


def batch_last(t: Tensor) -> Tensor:
    """A copy of ``t`` [B, ...] (same shape and values) stored with B innermost in memory at ``SMALL_BATCH`` or
    more environments, so that each entry is a contiguous [B] column for the formulations of
    :func:`compiling_columns`; below it, a contiguous copy (the tensor formulations run faster on it: B = 16,
    0.27 against 0.31 ms per compiled period)."""
    if t.shape[0] < SMALL_BATCH:
        return t.clone(memory_format=torch.contiguous_format)
    return t.movedim(0, -1).contiguous().movedim(-1, 0)


def small_sum(t: Tensor, dim: int, keepdim: bool = False) -> Tensor:
    """``t.sum(dim)`` for a short dimension (a few to a few dozen entries); under ``torch.compile``
    written out as elementwise additions, so that it fuses into the surrounding kernel."""
    if not torch.compiler.is_compiling():
        return t.sum(dim, keepdim=keepdim)
    out = add_all(t.unbind(dim))
    return out.unsqueeze(dim) if keepdim else out


def add_all(terms: Iterable[Tensor]) -> Tensor:
    """The sum of ``terms`` (a non-empty iterable of tensors) as a chain of elementwise additions."""
    return functools.reduce(operator.add, terms)
