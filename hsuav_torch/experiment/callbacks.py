"""Hydra callbacks of the app (``hydra.callbacks`` in conf/config.yaml): a sweep that stops cleanly on Ctrl-C, and a
sweep whose jobs come out identical said so at its end (:class:`SweepWarnings`).

A parallel launcher (joblib, submitit) runs the jobs in other processes. Left to itself, its parent process
turns a Ctrl-C into KeyboardInterrupt and kills the workers at once, some of them while they write their
partial results. :class:`SweepInterrupt` makes the first SIGINT/SIGTERM of the sweep's parent a request
instead: it leaves a marker file in the sweep directory, which every job watches (the app's
:class:`~hsuav_torch.experiment.app.StopOnSignal`). A running job then stops after its current controller
period and writes its partial results, and a job that has not started yet is skipped. The sweep ends when
they have, with exit status 1 and the jobs' partial results in place. A second signal aborts at once.
"""

from __future__ import annotations

import json
import logging
import signal
from pathlib import Path
from typing import Any

from hydra.experimental.callback import Callback
from omegaconf import DictConfig

from .outputs import write_json
from .run_warnings import identical_groups, tracking_signature

__all__ = ["SweepInterrupt", "SweepWarnings", "STOP_MARKER", "stop_marker", "identical_jobs"]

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


def identical_jobs(sweep_dir: str | Path) -> list[str]:
    """Compare the complete jobs of the sweep in ``sweep_dir`` (the directories holding a metrics.json of a run that
    reached its end) by their tracking errors (:func:`~hsuav_torch.experiment.run_warnings.tracking_signature`); for
    each group that agrees to round-off, a message naming its jobs, also appended to the ``warnings`` of each of
    their metrics.json. Returns the messages."""
    jobs = []
    for path in sorted(Path(sweep_dir).glob("*/metrics.json")):
        try:
            metrics = json.loads(path.read_text())
        except (OSError, ValueError):  # a job that failed while writing: its error.txt says why
            continue
        if not metrics.get("partial", True):
            jobs.append((path, metrics))
    out = []
    for dtype in sorted({m["config"]["sim"]["dtype"] for _, m in jobs}):
        same = [(p, m) for p, m in jobs if m["config"]["sim"]["dtype"] == dtype]
        for group in identical_groups([tracking_signature(m) for _, m in same], dtype):
            names = [same[i][0].parent.name for i in group]
            message = (f"jobs {', '.join(names)} come out identical to round-off (every tracked angle's RMS and peak "
                       "error): the settings they differ in change nothing in these runs")
            out.append(message)
            for i in group:
                path, metrics = same[i]
                metrics["warnings"] = list(metrics.get("warnings", ())) + [message]
                write_json(path, metrics)
    return out


class SweepWarnings(Callback):
    """At a multirun's end, in its parent process: a warning (the log and each job's metrics.json) for jobs that come
    out identical to round-off (:func:`identical_jobs`), a sweep whose comparison would show nothing."""

    def on_multirun_end(self, config: DictConfig, **kwargs: Any) -> None:
        for message in identical_jobs(config.hydra.sweep.dir):
            log.warning(message)
