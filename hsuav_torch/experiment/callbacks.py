"""Hydra callbacks of the app (``hydra.callbacks`` in conf/config.yaml): a sweep that stops cleanly on Ctrl-C.

A parallel launcher (joblib, submitit) runs the jobs in other processes. Left to itself, its parent process
turns a Ctrl-C into KeyboardInterrupt and kills the workers at once, some of them while they write their
partial results. :class:`SweepInterrupt` makes the first SIGINT/SIGTERM of the sweep's parent a request
instead: it leaves a marker file in the sweep directory, which every job watches (the app's
:class:`~hsuav_torch.experiment.app.StopOnSignal`). A running job then stops after its current controller
period and writes its partial results, and a job that has not started yet is skipped. The sweep ends when
they have, with exit status 1 and the jobs' partial results in place. A second signal aborts at once.
"""

from __future__ import annotations

import logging
import signal
from pathlib import Path
from typing import Any

from hydra.experimental.callback import Callback
from omegaconf import DictConfig

__all__ = ["SweepInterrupt", "STOP_MARKER", "stop_marker"]

log = logging.getLogger(__name__)
STOP_MARKER = ".stop_requested"


def stop_marker(sweep_dir: str | Path) -> Path:
    """The file whose presence asks every job of the sweep in ``sweep_dir`` to stop."""
    return Path(sweep_dir) / STOP_MARKER


class SweepInterrupt(Callback):
    """In a multirun's parent process: the first SIGINT or SIGTERM asks every job to stop (see the module); a second
    one interrupts at once."""

    def __init__(self) -> None:
        self.marker: Path | None = None
        self._requested = False
        self._previous: dict = {}

    def on_multirun_start(self, config: DictConfig, **kwargs: Any) -> None:
        self.marker = stop_marker(config.hydra.sweep.dir)
        self.marker.unlink(missing_ok=True)  # a reused sweep directory: an earlier sweep's request is not this one's
        self._previous = {s: signal.signal(s, self._handle) for s in (signal.SIGINT, signal.SIGTERM)}

    def on_multirun_end(self, config: DictConfig, **kwargs: Any) -> None:
        for s, handler in self._previous.items():
            signal.signal(s, handler)
        if self.marker is not None:
            self.marker.unlink(missing_ok=True)

    def _handle(self, signum: int, frame: object) -> None:
        assert self.marker is not None
        if self._requested:  # not the marker's existence: a job that got the same Ctrl-C may have written it first
            raise KeyboardInterrupt(f"signal {signum}")
        self._requested = True
        try:
            self.marker.parent.mkdir(parents=True, exist_ok=True)
            self.marker.write_text(f"signal {signum}\n")
        except OSError as err:  # never raise from a signal handler: the jobs that got the signal still stop
            log.error("could not write %s to stop the other jobs: %s", self.marker, err)
            return
        log.warning("signal %d: every job stops after its current controller period and writes its partial results; "
                    "jobs not started are skipped (again to abort at once)", signum)
