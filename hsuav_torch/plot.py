"""Redraw a run's figures from its saved signals, without simulating again.

    python -m hsuav_torch.plot RUN_DIR [--out DIR] [--format png|pdf|svg|eps] [--env N] [--dpi DPI] [--no-title]
                                       [--style NAME_OR_FILE]                                (console script hsuav-plot)

``RUN_DIR`` is a run directory holding ``trajectory.npz`` (written by every run that logs trajectories, see
:mod:`hsuav_torch.experiment.trajectory`). The figures are those the run wrote (the paper's Figs. 1-7 and
companions), for environment ``--env``, in ``--out`` (default: RUN_DIR/figures). For a paper: a vector format
(``--format pdf``, ``svg`` or ``eps``), ``--no-title`` (the caption describes the run) and ``--style`` (a matplotlib
style sheet, e.g. ``seaborn-v0_8-paper``, or an .mplstyle / rcParams file with the journal's fonts and sizes).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from .errors import ConfigError
from .experiment.figures import FORMATS, FigureJob, FigureStyle, available_processes, write_figures
from .experiment.trajectory import load_trajectory

__all__ = ["main"]


def main(argv: list[str] | None = None) -> int:
    """Command-line entry point; returns the exit status (2 when the run has no trajectory, the env is out of range or
    a figure option is invalid)."""
    p = argparse.ArgumentParser(prog="hsuav-plot", description=__doc__.split("\n\n")[0])
    p.add_argument("run", type=Path, help="a run directory, e.g. runs/2026-12-16/10-00-00")
    p.add_argument("--out", type=Path, help="where to write the figures (default: RUN/figures)")
    p.add_argument("--format", default="png", choices=FORMATS, help="file format (pdf, svg, eps: vector)")
    p.add_argument("--env", type=int, default=0, help="the environment (batch position) to plot (default 0)")
    p.add_argument("--dpi", type=float, help="resolution in dots per inch (default: the style's savefig.dpi, else 110)")
    p.add_argument("--no-title", action="store_true", help="no run-description titles (a paper's caption says it)")
    p.add_argument("--style", default="", help="a matplotlib style name (matplotlib.pyplot.style.available) or the "
                   "path of an .mplstyle / rcParams file; the figures' font sizes scale with its font.size")
    a = p.parse_args(argv)
    try:
        style = FigureStyle.of(a.dpi, not a.no_title, a.style, keys=("--dpi", "--no-title", "--style"))
    except ConfigError as err:
        print(f"hsuav-plot: {err}", file=sys.stderr)
        return 2
    path = a.run / "trajectory.npz"
    if not path.is_file():
        print(f"hsuav-plot: {path} not found (a run writes it when it logs trajectories: sim.log_dt > 0, "
              "logger.trajectory=true)", file=sys.stderr)
        return 2
    result, meta = load_trajectory(path)
    n_envs = result.signals["x"].shape[1]
    if not 0 <= a.env < n_envs:
        print(f"hsuav-plot: --env {a.env} outside the run's {n_envs} environments", file=sys.stderr)
        return 2
    title = meta.get("title", "").replace("env 0", f"env {a.env}")
    (figs,) = write_figures([FigureJob(result, a.out or a.run / "figures", title, a.env, a.format, style)],
                            available_processes())
    print("\n".join(str(f) for f in figs.values()))
    return 0


if __name__ == "__main__":
    sys.exit(main())
