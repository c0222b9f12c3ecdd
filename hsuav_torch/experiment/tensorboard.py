"""TensorBoard logging of a run: signals of the first environment, batch statistics, figures."""

from __future__ import annotations

import math
from pathlib import Path

import matplotlib.pyplot as plt
from torch.utils.tensorboard import SummaryWriter

from ..sim.result import SimResult

__all__ = ["TensorBoardLogger"]

_ANGLES = {"gamma", "chi", "alpha", "beta", "mu", "p", "q", "r", "delta_e", "delta_a", "delta_r"}


class TensorBoardLogger:
    """Writes a :class:`SimResult` to TensorBoard event files under ``log_dir``.

    Scalars are tagged ``<signal>/<component>`` for environment 0 (angles and rates in deg, deg/s),
    ``metrics/<name>/<stat>`` for batch statistics, figures under ``figures/<name>``.
    """

    def __init__(self, log_dir: Path) -> None:
        self.writer = SummaryWriter(log_dir=str(log_dir))

    def log_signals(self, result: SimResult, names: tuple[str, ...] = ("x", "u"), env: int = 0) -> None:
        """Every component of each named signal of environment ``env``, one point per logged sample."""
        steps = (result.time * 1000.0).round().long().tolist()  # global step = time in ms
        for name in names:
            if name not in result.signals:
                continue
            sig = result.signals[name][:, env]
            for j, comp in enumerate(result.components[name]):
                k = 180.0 / math.pi if comp in _ANGLES else 1.0
                col = (sig[..., j] * k).tolist()
                for step, v in zip(steps, col):
                    self.writer.add_scalar(f"{name}/{comp}", v, step)

    def log_metric_stats(self, stats: dict[str, dict[str, float]]) -> None:
        """Batch statistics ``{metric: {stat: value}}`` as scalars ``metrics/<metric>/<stat>``."""
        for metric, s in stats.items():
            for stat, v in s.items():
                self.writer.add_scalar(f"metrics/{metric}/{stat}", v, 0)

    def log_figure_png(self, tag: str, path: Path) -> None:
        """A PNG written by :mod:`.figures`, as an image."""
        img = plt.imread(str(path))[..., :3]
        self.writer.add_image(f"figures/{tag}", img, 0, dataformats="HWC")

    def close(self) -> None:
        """Flush and close the event file."""
        self.writer.flush()
        self.writer.close()
