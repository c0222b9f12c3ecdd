"""A run's logged signals as one file, ``trajectory.npz``, so that its figures can be redrawn without simulating.

The file is a NumPy archive (``numpy.load``; SciPy and MATLAB readers exist): ``time`` [T] (s) and one array
``signal/<name>`` [T, B, n] per logged signal (B = 1 for the weights of environment 0), in SI units and rad
(the ``units`` of each component are in ``meta``), and ``meta``, a JSON string with the component names, the
units, the figure title and what the run was (scenario, mode, batch size).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import torch

from ..sim.result import SimResult, signal_units
from .outputs import write_atomic

__all__ = ["save_trajectory", "load_trajectory"]

def save_trajectory(result: SimResult, path: Path, title: str = "") -> Path:
    """Write ``result``'s logged signals to ``path`` (``trajectory.npz``) atomically; ``title`` labels the figures."""
    meta = {"components": {k: list(v) for k, v in result.components.items()},
            "units": {k: signal_units(k, tuple(v)) for k, v in result.components.items()},
            "title": title, "scenario": result.info.get("scenario"), "mode": result.info.get("mode"),
            "partial": bool(result.partial)}
    arrays = {"time": result.time.double().numpy(), "meta": np.array(json.dumps(meta))}
    arrays.update({f"signal/{k}": v.cpu().numpy() for k, v in result.signals.items()})

    # Not compressed: the float signals compress by ~20 % only, at many times the write time (docs/performance.md).
    def write(tmp: Path) -> None:
        with open(tmp, "wb") as fh:  # a file object: np.savez would append .npz to the temporary name
            np.savez(fh, **arrays)

    return write_atomic(path, write)


def load_trajectory(path: Path) -> tuple[SimResult, dict]:
    """(the run's signals as a :class:`SimResult` without metrics, the file's ``meta``) from a ``trajectory.npz``."""
    with np.load(path, allow_pickle=False) as data:
        meta = json.loads(str(data["meta"]))
        signals = {k[len("signal/"):]: torch.from_numpy(data[k]) for k in data.files if k.startswith("signal/")}
        time = torch.from_numpy(data["time"])
    result = SimResult(time=time, signals=signals, components={k: tuple(v) for k, v in meta["components"].items()},
                       partial=meta.get("partial", False), info={"scenario": meta.get("scenario"),
                                                                  "mode": meta.get("mode")})
    return result, meta
