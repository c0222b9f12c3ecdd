"""A run's progress wherever it goes: a tqdm bar on a terminal, log lines at a steady wall-time interval elsewhere.

:func:`~hsuav_torch.experiment.simulation.simulate` calls its ``progress`` callable with the fraction of the run
done (every 500 controller periods). On a terminal that fraction moves a bar; with stderr a file or a pipe (nohup,
Slurm, a CI log, Hydra's job log) a bar would be one line rewritten in place, so the reporter writes a line through
the ``logging`` logger of the app instead (Hydra's job log file gets it too) once every ``sim.progress_interval_s``
seconds of wall time: the simulated time done, the rate (simulated s per wall s and environment steps per s) and
the wall time left at that rate.
"""

from __future__ import annotations

import logging
import math
import sys
import time
from typing import Callable

from ..errors import ConfigError

__all__ = ["ProgressLog", "ProgressBar", "progress_reporter", "check_interval"]


def check_interval(interval_s: float) -> float:
    """``sim.progress_interval_s`` if it is a positive finite number of seconds, else a ConfigError naming it."""
    if isinstance(interval_s, bool) or not isinstance(interval_s, (int, float)) or not (
            math.isfinite(interval_s) and interval_s > 0):
        raise ConfigError("sim.progress_interval_s", interval_s, "a positive finite number of seconds of wall time")
    return float(interval_s)


class ProgressLog:
    """The progress of a run as log lines, one every ``interval_s`` seconds of wall time at most.

    Parameters
    ----------
    duration : float, s, the run's simulated time.
    interval_s : float, s of wall time between two lines (> 0).
    env_steps_per_s : float, environment steps per simulated second: the batch size over the plant step (B / dt).
    logger : where the lines go.  label : a prefix of each line (the job of a sweep), or "".
    clock : wall time (s), monotonic.

    Called with the fraction done (0..1) as :func:`~hsuav_torch.experiment.simulation.simulate` calls its
    ``progress`` (the app also calls it at every logged sample). The first call starts the clock (the run's build
    and trim are behind it) and writes nothing; a later call writes a line when ``interval_s`` has passed since the
    last one and the run has moved on since. The rate is measured over the calls
    since the previous line, so that a compile at the run's start does not slow the estimate of the time left for
    the rest of the run. :meth:`close` writes a last line with the whole run's rate.
    """

    def __init__(self, duration: float, interval_s: float, env_steps_per_s: float, logger: logging.Logger,
                 label: str = "", clock: Callable[[], float] = time.monotonic) -> None:
        self.duration, self.interval_s, self.env_steps_per_s = duration, interval_s, env_steps_per_s
        self.logger, self.label, self.clock = logger, label, clock
        self._start: tuple[float, float] | None = None  # (wall time, simulated time) of the first call
        self._last: tuple[float, float] | None = None  # ... of the last line (or the first call)
        self.lines = 0

    def __call__(self, fraction: float) -> None:
        now, t = self.clock(), fraction * self.duration
        if self._start is None:
            self._start = self._last = (now, t)
            return
        if now - self._last[0] >= self.interval_s and t > self._last[1]:
            self._line(now, t, self._last)
            self._last = (now, t)

    def close(self, fraction: float) -> None:
        """The run's last line: the simulated time reached (``fraction`` of the run), at the whole run's rate."""
        if self._start is not None:
            self._line(self.clock(), fraction * self.duration, self._start, done=True)

    def _line(self, now: float, t: float, since: tuple[float, float], done: bool = False) -> None:
        wall, rate = now - self._start[0], (t - since[1]) / max(now - since[0], 1e-9)  # simulated s per wall s
        if done:
            left = "done" if t >= self.duration * (1 - 1e-9) else "stopped before the end"  # k dtc: round-off
        else:
            left = f"about {(self.duration - t) / rate:.0f} s left" if rate > 0 else "no rate yet"
        self.logger.info("%sprogress: %.2f of %.2f s simulated (%.0f %%), %.1f s wall; %.3g simulated s per wall s "
                         "(%.3g env-steps/s); %s", self.label, t, self.duration, 100.0 * t / self.duration, wall,
                         rate, rate * self.env_steps_per_s, left)
        self.lines += 1


class ProgressBar:
    """A tqdm bar over the simulated time (s), called with the fraction done; in a multirun one line per job,
    labelled ``desc`` at line ``position``."""

    def __init__(self, duration: float, desc: str = "simulating", position: int | None = None) -> None:
        from tqdm.auto import tqdm

        self.duration = duration
        self.bar = tqdm(total=duration, desc=desc, unit="s", position=position, leave=True, mininterval=0.5,
                        bar_format="{desc}: {percentage:3.0f}%|{bar}| {n:.1f}/{total:.1f} s simulated "
                                   "[{elapsed}<{remaining}]")

    def __call__(self, fraction: float) -> None:
        self.bar.n = round(fraction * self.duration, 3)
        self.bar.refresh()

    def close(self, fraction: float) -> None:
        """Move the bar to ``fraction`` of the run (where it ended) and close it."""
        self(fraction)
        self.bar.close()


def progress_reporter(enabled: bool, interval_s: float, duration: float, env_steps_per_s: float,
                      logger: logging.Logger, job: tuple[int, str] | None = None) -> ProgressBar | ProgressLog | None:
    """The run's progress reporter: a :class:`ProgressBar` when stderr is a terminal, else a :class:`ProgressLog`
    every ``interval_s`` s of wall time (``sim.progress_interval_s``, checked here); None when ``enabled``
    (``sim.progress``) is false. ``job``: (number, override dirname) of a job of a multirun, which labels its bar
    or its lines."""
    interval_s = check_interval(interval_s)
    if not enabled:
        return None
    if sys.stderr.isatty():
        if job is None:
            return ProgressBar(duration)
        return ProgressBar(duration, f"job {job[0]} {job[1]}"[:60], job[0])
    return ProgressLog(duration, interval_s, env_steps_per_s, logger, "" if job is None else f"job {job[0]}: ")
