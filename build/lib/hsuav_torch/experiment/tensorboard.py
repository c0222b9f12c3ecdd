"""TensorBoard logging of a run: signals of environment 0, weights (the paper's Fig. 7), metrics, figures."""

from __future__ import annotations

import math
import re
from pathlib import Path

import matplotlib.pyplot as plt
from torch.utils.tensorboard import SummaryWriter
from torch.utils.tensorboard.summary import hparams

from ..sim.result import SimResult

__all__ = ["TensorBoardLogger"]

_RAD = {"x": {"gamma", "chi", "alpha", "beta", "mu", "p", "q", "r"}, "u": {"delta_e", "delta_a", "delta_r"},
        "u_cmd": {"delta_e", "delta_a", "delta_r"}}
_WEIGHTS = re.compile(r"^((?:W|V|C|Wd)\d)_env0$")
_ANGLE_SIGNALS = {"x2d", "x3d", "x2c", "x1c", "ref1", "z1", "z2", "z3", "N1", "N2", "N3", "r2", "v3"}


class TensorBoardLogger:
    """Writes a :class:`SimResult` to TensorBoard event files under ``log_dir``.

    Tags: ``<signal>/<component>`` for environment 0 (angles in deg, rates in deg/s; global step =
    time in ms), ``weights/W3/w<i>_<j>`` per-element traces and ``weights/W3`` histograms of
    environment 0's step-3 output weights (likewise ``weights/V3``, ``weights/W2``, ...), ``weights/<loop>/<tensor>_norm`` (mean over the batch is in the
    metrics), ``metrics/<name>/<stat>`` batch statistics, ``figures/<name>`` images, and hparams.
    """

    def __init__(self, log_dir: Path) -> None:
        self.log_dir = Path(log_dir)
        self.writer = SummaryWriter(log_dir=str(log_dir))

    def log_signals(self, result: SimResult, env: int = 0) -> None:
        """Every component of every logged signal of environment ``env``, one point per logged sample."""
        steps = (result.time * 1000.0).round().long().tolist()
        for name, sig in result.signals.items():
            if _WEIGHTS.match(name):
                continue
            e = 0 if sig.shape[1] == 1 else env
            for j, comp in enumerate(result.components[name]):
                deg = name in _ANGLE_SIGNALS or comp in _RAD.get(name, ())
                col = (sig[:, e, j].double() * (180.0 / math.pi if deg else 1.0)).tolist()
                tag = f"weights/{name[len('weight_norm_'):]}/{comp}_norm" if name.startswith("weight_norm_") \
                    else f"{name}/{comp}"
                for step, v in zip(steps, col):
                    self.writer.add_scalar(tag, v, step)

    def log_weights(self, result: SimResult, histograms: int = 50) -> None:
        """Per-element traces and histograms (``histograms`` evenly spaced samples) of every adapted tensor
        of environment 0: ``weights/W3`` (the paper's Fig. 7), ``weights/V3``, ``weights/W2``, ... (centres
        and widths of the fully tuned RBF as their change from the initial grid)."""
        steps = (result.time * 1000.0).round().long().tolist()
        for name, sig in result.signals.items():
            m = _WEIGHTS.match(name)
            if not m:
                continue
            tag = f"weights/{m.group(1)}"
            w = sig[:, 0].double()
            for j, comp in enumerate(result.components[name]):
                for step, v in zip(steps, w[:, j].tolist()):
                    self.writer.add_scalar(f"{tag}/{comp}", v, step)
            n = w.shape[0]
            for i in sorted({round(k * (n - 1) / max(histograms - 1, 1)) for k in range(min(histograms, n))}):
                self.writer.add_histogram(tag, w[i], steps[i])

    def log_metric_stats(self, summary: dict) -> None:
        """Batch statistics of metrics.json's channels and control blocks as ``metrics/...`` scalars."""
        for ch, block in summary["channels"].items():
            for name, stats in block.items():
                for stat, v in stats.items():
                    self.writer.add_scalar(f"metrics/{ch}_{name}/{stat}", v, 0)
        for name, stats in summary["control"].items():
            for stat, v in stats.items():
                self.writer.add_scalar(f"metrics/{name}/{stat}", v, 0)
        self.writer.add_scalar("metrics/n_diverged", summary["n_diverged"], 0)

    def log_hparams(self, hp: dict, summary: dict) -> None:
        """Hyper-parameters and final metrics, for the HParams dashboard of a sweep."""
        metrics = {"hparam/n_diverged": float(summary["n_diverged"])}
        for ch, block in summary["channels"].items():
            key = "rms" if ch == "V" else "rms_deg"
            metrics[f"hparam/{ch}_{key}_mean"] = block[key]["mean"]
        metrics["hparam/effort_rms_deg_mean"] = summary["control"]["effort_rms_deg"]["mean"]
        exp, ssi, sei = hparams({k: v for k, v in hp.items() if isinstance(v, (int, float, str, bool))}, metrics)
        fw = self.writer._get_file_writer()
        for s in (exp, ssi, sei):
            fw.add_summary(s)
        for k, v in metrics.items():
            self.writer.add_scalar(k, v, 0)

    def log_figure_png(self, tag: str, path: Path) -> None:
        """A PNG written by :mod:`.figures`, as an image."""
        img = plt.imread(str(path))[..., :3]
        self.writer.add_image(f"figures/{tag}", img, 0, dataformats="HWC")

    def close(self) -> None:
        """Flush and close the event file."""
        self.writer.flush()
        self.writer.close()
