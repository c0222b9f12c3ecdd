"""A batched parameter grid: every combination of some controller and approximator numbers, each flown with the
run's Monte-Carlo environments, in one batch.

``grid: {controller.k2: [8, 11, 14], approximator.loop3.gamma_w: [3, 10]}`` with ``sim.batch_size=32`` flies
6 points x 32 environments = 192 environments in one run. The batch is point-major: environment j of point g sits
at batch position g B + j. Every point flies the same vehicles (environment j has the same uncertainty draws,
sensor noise and faults in every point: the comparison between points is paired), and the per-point metrics equal
those of separate runs with the same seed and the point's values. The values reach the controller as tensors [B]
(:data:`~hsuav_torch.control.dsc.CONTROLLER_PARAMETERS`, :data:`~hsuav_torch.control.dsc.APPROXIMATOR_PARAMETERS`),
so a compiled period serves every point, and every other value, with one graph.
"""

from __future__ import annotations

import copy
import itertools
import numbers
from dataclasses import dataclass
from typing import Any, Sequence

import torch
from torch import Tensor

from ..approximators import APPROXIMATOR_PARAMETERS
from ..control.dsc import CONTROLLER_PARAMETERS, LOOP_OUTPUTS
from ..errors import ConfigError
from ..sim.result import Sample, SimResult
from .instantiate import approximator_arguments

__all__ = ["ParameterGrid", "parameter_grid", "grid_keys", "flatten_grid", "point_config", "point_signals",
           "point_result"]


def grid_keys() -> list[str]:
    """Every key a grid may vary: ``seed`` (each point's own uncertainty draws, sensor noise and MLP initial
    weights), ``controller.<name>`` and ``approximator.<loop>.<name>``."""
    return (["seed"] + [f"controller.{k}" for k in CONTROLLER_PARAMETERS]
            + [f"approximator.{loop}.{k}" for loop in LOOP_OUTPUTS for k in APPROXIMATOR_PARAMETERS])


def flatten_grid(node: Any, prefix: str = "") -> dict[str, Any]:
    """``{dotted key: values}`` from a grid given nested (``{controller: {k2: [...]}}``, what ``+grid.controller.k2=``
    overrides build) or with dotted keys (``{"controller.k2": [...]}``), or both."""
    out: dict[str, Any] = {}
    for key, value in (node or {}).items():
        full = f"{prefix}{key}"
        if hasattr(value, "items"):
            out.update(flatten_grid(value, f"{full}."))
        else:
            out[full] = value
    return out


@dataclass(frozen=True)
class ParameterGrid:
    """The points of a grid and where their environments sit in the batch.

    Attributes
    ----------
    keys : the varied config keys, in the grid's order.
    points : one ``{key: value}`` per point, every combination (the last key varies fastest).
    batch_size : B, environments per point; the run's batch is ``len(points) * B``.
    """

    keys: tuple[str, ...]
    points: tuple[dict[str, float | int], ...]
    batch_size: int

    @property
    def size(self) -> int:
        """G, the number of points."""
        return len(self.points)

    @property
    def total_batch_size(self) -> int:
        """G B, the environments of the run."""
        return self.size * self.batch_size

    def values(self, key: str, dtype: torch.dtype = torch.float64, device: torch.device | str | None = None) -> Tensor:
        """The value of ``key`` at every batch position, [G B] (point-major)."""
        per_point = torch.tensor([p[key] for p in self.points], dtype=dtype, device=device)
        return per_point.repeat_interleave(self.batch_size)

    def seeds(self, seed: int) -> int | list[int]:
        """The seed of every batch position when the grid varies ``seed`` (a list [G B]), else ``seed`` itself."""
        if "seed" not in self.keys:
            return seed
        return [int(p["seed"]) for p in self.points for _ in range(self.batch_size)]

    def environment_ids(self, env_ids: Sequence[int]) -> list[int]:
        """The environment index of every batch position: the run's ``env_ids`` (B of them) repeated per point."""
        return [int(i) for _ in self.points for i in env_ids]

    def point(self, position: int) -> int:
        """The point of batch position ``position``."""
        return position // self.batch_size

    def overrides(self, g: int) -> list[str]:
        """The Hydra overrides that fly point ``g`` as a run of its own: ``["controller.k2=8", ...]``."""
        return [f"{k}={_text(self.points[g][k])}" for k in self.keys]

    def rows(self, n_rows: int, g: int) -> slice:
        """The rows of point ``g`` in a per-environment tensor [G B, ...] (``n_rows`` = G B) or in a per-point one
        [G, ...] (the adapted tensors of each point's environment 0, ``n_rows`` = G)."""
        if n_rows == self.total_batch_size:
            return slice(g * self.batch_size, (g + 1) * self.batch_size)
        if n_rows == self.size:
            return slice(g, g + 1)
        raise ValueError(f"a tensor of {n_rows} rows is neither per environment ({self.total_batch_size}) nor per "
                         f"grid point ({self.size})")

    def label(self, g: int) -> str:
        """A short name of point ``g`` for directories and titles: ``k2=8,loop3.gamma_w=3``."""
        return ",".join(f"{k.removeprefix('controller.').removeprefix('approximator.')}={_text(self.points[g][k])}"
                        for k in self.keys)


def _text(v: float | int) -> str:
    """A grid value as an override writes it: an int (a seed) in full, a float in its shortest form."""
    return str(v) if isinstance(v, int) else f"{v:g}"


def parameter_grid(cfg) -> ParameterGrid | None:
    """The grid of a config (``cfg.grid``), or None when it has none; checks its keys and values.

    Raises :class:`ConfigError` naming ``grid.<key>`` for a key that is not a per-environment parameter (see
    :func:`grid_keys`), for a parameter the loop's approximator kind does not have, or for values that are not a
    non-empty list of distinct numbers. The values themselves are checked by :func:`point_config` and the config's
    validation of each point."""

    flat = flatten_grid(cfg.grid)
    if not flat:
        return None
    allowed = grid_keys()
    for key, values in flat.items():
        if key not in allowed:
            raise ConfigError(f"grid.{key}", values, "a per-environment parameter: controller.<name> or "
                              "approximator.<loop>.<name>, one of " + ", ".join(allowed))
        if key.startswith("approximator."):
            loop, name = key.split(".")[1:]
            loop_cfg = getattr(cfg.approximator, loop)
            cls, kw = approximator_arguments(loop_cfg, cfg.seed, f"approximator.{loop}")
            if name not in kw:
                raise ConfigError(f"grid.{key}", values, f"a parameter of {loop}'s approximator "
                                  f"{cls.__qualname__} (kind {loop_cfg.kind!r}; it has none called {name!r})")
        if isinstance(values, (str, bytes)) or not isinstance(values, Sequence) and not hasattr(values, "__iter__"):
            raise ConfigError(f"grid.{key}", values, "a list of numbers, e.g. [8, 11, 14]")
        values = list(values)
        if not values or not all(isinstance(v, numbers.Real) and not isinstance(v, bool) for v in values):
            raise ConfigError(f"grid.{key}", values, "a non-empty list of numbers, e.g. [8, 11, 14]")
        if len(set(values)) != len(values):
            raise ConfigError(f"grid.{key}", values, "distinct values (a repeated point would be flown twice)")
        if key == "seed" and not all(isinstance(v, numbers.Integral) and 0 <= v < 2**63 for v in values):
            raise ConfigError("grid.seed", values, "integers in [0, 2**63)")
    keys = tuple(flat)
    typed = [[int(v) if k == "seed" else float(v) for v in flat[k]] for k in keys]
    points = tuple(dict(zip(keys, combo)) for combo in itertools.product(*typed))
    return ParameterGrid(keys, points, cfg.sim.batch_size)


def point_config(cfg, point: dict[str, float]):
    """A copy of the config ``cfg`` (an ExperimentConfig) with the values of ``point`` set and no grid: the config of
    a separate run that flies that point."""
    out = copy.deepcopy(cfg)
    out.grid = {}
    for key, value in point.items():
        *path, name = key.split(".")
        node = out
        for part in path:
            node = getattr(node, part)
        setattr(node, name, value)
    return out


def point_signals(signals: dict[str, tuple[Tensor, tuple[str, ...]]], grid: ParameterGrid, g: int
                  ) -> dict[str, tuple[Tensor, tuple[str, ...]]]:
    """Point ``g``'s part of one logged sample (name -> (values [G B, n] or [G, n], component names)); of a
    :class:`~hsuav_torch.sim.result.Sample`, a Sample of the point's rows of its blocks."""
    if isinstance(signals, Sample):
        return signals.rows(lambda n: grid.rows(n, g))
    return {k: (v[grid.rows(v.shape[0], g)], comps) for k, (v, comps) in signals.items()}


def point_result(result: SimResult, grid: ParameterGrid, g: int) -> SimResult:
    """Point ``g``'s part of a grid run's result, as a separate run of that point would return it: its environments'
    signals [T, B, ...] and metrics [B], its divergence records and fit-range counts (``info["grid"]`` left out)."""
    info = {k: v for k, v in result.info.items() if k != "grid"}
    info["divergences"] = [d for d in result.info["divergences"] if d.get("grid_point") == g]
    info["fit_range_exit_steps"] = result.info["fit_range_exit_steps"][grid.rows(grid.total_batch_size, g)]
    if "env_ids" in info:
        info["env_ids"] = info["env_ids"][grid.rows(grid.total_batch_size, g)]
    if "reasons" in info.get("feasibility", {}):
        info["feasibility"] = {**info["feasibility"],
                               "reasons": info["feasibility"]["reasons"][grid.rows(grid.total_batch_size, g)]}
    return SimResult(time=result.time,
                     signals={k: v[:, grid.rows(v.shape[1], g)] for k, v in result.signals.items()},
                     components=dict(result.components),
                     metrics={k: v[grid.rows(v.shape[0], g)] for k, v in result.metrics.items()},
                     partial=result.partial, info=info)
