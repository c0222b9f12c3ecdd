"""Figures of a run as PNG, PDF, SVG or EPS files (matplotlib, Agg backend), labelled with units.

:func:`paper_figures` writes the paper's Figs. 1-7 (gamma/theta, p, alpha, beta, q, r tracking with
command and reference, and the W3 weights), plus bank, tracking errors and control surfaces. How they look for a
paper (:class:`FigureStyle`): the resolution, the run-description titles on or off, and a matplotlib style sheet (a
name or an .mplstyle / rcParams file), whose ``font.size`` the figures' own font sizes scale with.
"""

from __future__ import annotations

import math
import multiprocessing
import os
import signal
import sys
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import NamedTuple, Sequence

import matplotlib

matplotlib.use("Agg")
# The backend is loaded now, not at the first figure: a Ctrl-C landing in its module initialisation while the
# outputs are written would surface as an ImportError.
import matplotlib.backends.backend_agg  # noqa: E402,F401
import matplotlib.pyplot as plt  # noqa: E402
from matplotlib.ticker import MaxNLocator  # noqa: E402
import numpy as np  # noqa: E402
import torch  # noqa: E402

from ..errors import ConfigError  # noqa: E402
from ..sim.result import SimResult  # noqa: E402
from .outputs import write_atomic  # noqa: E402

__all__ = ["FIGURES", "FORMATS", "FigureJob", "FigureStyle", "figure_options", "paper_figures", "write_figures",
           "available_processes", "plot_states", "plot_controls", "plot_comparison"]

FORMATS = ("png", "pdf", "svg", "eps")  # pdf, svg, eps: vector (eps has no transparency: bands are drawn opaque)
DEFAULT_DPI = 110.0
# A 5-95 % band needs at least 20 environments to leave one outside each end; below that the band is the min-max.
_PERCENTILE_MIN_ENVS = 20


class FigureStyle(NamedTuple):
    """How the figures look.

    dpi : float or None, dots per inch of raster formats (and of the raster parts of vector ones); None: the style
        sheet's ``savefig.dpi`` if it sets one, else :data:`DEFAULT_DPI`.
    titles : bool, the run's description (scenario, approximator, B, seed) over each figure; False for a paper,
        whose caption says it (panel titles that tell panels apart stay).
    style : str, a matplotlib style sheet: a name among ``matplotlib.pyplot.style.available`` or the path of an
        .mplstyle / rcParams file (``key: value`` lines); "" for matplotlib's defaults.
    """

    dpi: float | None = None
    titles: bool = True
    style: str = ""

    @classmethod
    def of(cls, dpi: float | None = None, titles: bool = True, style: str | None = "",
           keys: tuple[str, str, str] = ("dpi", "titles", "style")) -> "FigureStyle":
        """A checked style; a bad value raises :class:`~hsuav_torch.errors.ConfigError` naming its key in ``keys``
        (the config keys or command-line options the values came from)."""
        if dpi is not None and (isinstance(dpi, bool) or not isinstance(dpi, (int, float)) or not 0 < dpi <= 2400
                                or not math.isfinite(dpi)):
            raise ConfigError(keys[0], dpi, "a resolution in (0, 2400] dots per inch (or null: the style's or 110)")
        if not isinstance(titles, bool):
            raise ConfigError(keys[1], titles, "true or false")
        style = style or ""
        if not isinstance(style, str):
            raise ConfigError(keys[2], style, "a matplotlib style name or the path of an .mplstyle file")
        if style and style not in (*plt.style.available, "default"):
            path = Path(style).expanduser()
            if not path.is_file():
                raise ConfigError(keys[2], style, f"a matplotlib style name ({', '.join(sorted(plt.style.available))}) "
                                  "or the path of an existing .mplstyle / rcParams file")
            _check_rc_file(path, keys[2])
            style = str(path.resolve())
        return cls(None if dpi is None else float(dpi), titles, style)

    def rc(self) -> list:
        """The style list for ``matplotlib.pyplot.style.context``: the sheet, then the resolution."""
        sheets: list = [self.style] if self.style else []
        if self.dpi is not None:
            sheets.append({"savefig.dpi": self.dpi})
        return sheets


def _check_rc_file(path: Path, key: str) -> None:
    """Every ``key: value`` line of the rcParams file ``path`` names a matplotlib rcParam and a valid value."""
    for n, raw in enumerate(path.read_text(encoding="utf-8").splitlines(), 1):
        line = raw.split("#", 1)[0].strip()
        if not line:
            continue
        name, sep, value = (s.strip() for s in line.partition(":"))
        if not sep or name not in matplotlib.rcParams:
            raise ConfigError(key, str(path), f"an rcParams file; line {n} ({raw.strip()!r}) is not 'rcparam: value'")
        try:
            matplotlib.RcParams({name: value.strip("'\"")})
        except (ValueError, KeyError) as err:
            raise ConfigError(key, str(path), f"an rcParams file; line {n}: {err}") from None


def figure_options(logger: object) -> dict:
    """``{"fmt": ..., "style": FigureStyle}`` (:class:`FigureJob`'s fields) of a run's figures from its logger config
    (``figure_dpi``, ``figure_titles``, ``figure_style``, ``figure_format``), checked: a bad value raises
    :class:`~hsuav_torch.errors.ConfigError` naming its ``logger.*`` key."""
    style = FigureStyle.of(getattr(logger, "figure_dpi", None), getattr(logger, "figure_titles", True),
                           getattr(logger, "figure_style", ""),
                           keys=("logger.figure_dpi", "logger.figure_titles", "logger.figure_style"))
    fmt = getattr(logger, "figure_format", "png")
    if fmt not in FORMATS:
        raise ConfigError("logger.figure_format", fmt, f"one of {', '.join(FORMATS)}")
    return {"fmt": fmt, "style": style}


def _fs(points: float) -> float:
    """A font size of the house layout (set for matplotlib's 10 pt default), scaled with the style's ``font.size``."""
    return points * float(matplotlib.rcParams["font.size"]) / 10.0


def _heading(title: str | None, what: str = "") -> str | None:
    """A figure's title: the run's ``title`` and what the figure shows, one a line; None when titles are off."""
    if title is None:
        return None
    return "\n".join(s for s in (title, what) if s) or None

_DEG = 180.0 / math.pi
_LABELS = {
    "gamma": ("flight-path angle γ (the paper's θ)", "deg"), "chi": ("heading χ", "deg"),
    "alpha": ("angle of attack α", "deg"), "beta": ("sideslip β", "deg"), "mu": ("velocity bank μ", "deg"),
    "p": ("roll rate p", "deg/s"), "q": ("pitch rate q", "deg/s"), "r": ("yaw rate r", "deg/s"),
}
_STATE_AXES = {
    "h": ("altitude h", "km", 1e-3), "V": ("speed V", "m/s", 1.0), "gamma": ("flight-path angle γ", "deg", _DEG),
    "chi": ("heading χ", "deg", _DEG), "alpha": ("angle of attack α", "deg", _DEG),
    "beta": ("sideslip β", "deg", _DEG), "mu": ("velocity bank μ", "deg", _DEG),
    "p": ("roll rate p", "deg/s", _DEG), "q": ("pitch rate q", "deg/s", _DEG), "r": ("yaw rate r", "deg/s", _DEG),
}


def _finish(fig: plt.Figure, path: Path) -> Path:
    """Lay out, write atomically (an interrupted write leaves no truncated file) and close ``fig``, at the style's
    ``savefig.dpi`` (:class:`FigureStyle`), else :data:`DEFAULT_DPI`."""
    fig.tight_layout()
    dpi = matplotlib.rcParams["savefig.dpi"]
    dpi = DEFAULT_DPI if dpi == "figure" else dpi
    try:
        write_atomic(path, lambda tmp: fig.savefig(tmp, dpi=dpi, format=path.suffix.lstrip(".") or "png"))
    finally:
        plt.close(fig)
    return path


# Below this (deg or deg/s) a channel is round-off, not a signal: an unexcited lateral channel is ~1e-15 deg.
_ZERO_DEG = 1e-9


def _hold_round_off(ax: plt.Axes, unit: str) -> None:
    """Draw ``ax`` (linear, its lines data) as constant, with a note, if its lines vary by round-off only: by at most
    sqrt(eps) of the least precise of their dtypes relative to their magnitude (1 ``unit`` near zero), e.g. a surface
    held at -9.486 deg that wanders by 1e-12 deg, or an unexcited rudder at 1e-15 deg. Autoscaled, matplotlib would
    magnify that round-off over the whole axis, where it looks like chatter. For angles, rates, surfaces and errors
    (deg, deg/s), whose magnitude is a few units: sqrt(eps) of a large offset (h, V) would hide real motion."""
    data = [np.asarray(line.get_ydata()) for line in ax.get_lines()]
    y = np.concatenate([d.ravel() for d in data]).astype(np.float64) if data else np.empty(0)
    y = y[np.isfinite(y)]
    if not y.size or ax.get_yscale() != "linear":
        return
    eps = max(np.finfo(d.dtype if np.issubdtype(d.dtype, np.floating) else np.float64).eps for d in data)
    lo, hi = float(y.min()), float(y.max())
    mid, scale = 0.5 * (lo + hi), max(1.0, 0.5 * (abs(lo) + abs(hi)))
    if hi - lo > math.sqrt(eps) * scale:
        return
    ax.set_ylim(mid - 0.05 * scale, mid + 0.05 * scale)
    ax.ticklabel_format(axis="y", useOffset=False)
    note = "constant" if hi == lo else f"constant to round-off (varies by {hi - lo:.1g}{' ' + unit if unit else ''})"
    ax.text(0.5, 0.12, note, ha="center", transform=ax.transAxes, fontsize=_fs(8))


def _tracking(result: SimResult, channel: str, env: int, path: Path, title: str | None) -> Path:
    """Command, reference and actual of ``channel`` for environment ``env``; for a batch, the band of the actual over
    every environment (5-95 % from 20 environments on, below that min-max); a channel that is numerically zero is
    drawn as zero and says so."""
    t = result.time.numpy()
    label, unit = _LABELS[channel]
    fig, ax = plt.subplots(figsize=(7.5, 3.6))
    every = result.signal("x", channel).double().numpy() * _DEG  # [T, B]
    if np.abs(every).max() < _ZERO_DEG:
        ax.plot(t, np.zeros_like(t), lw=1.4, label="actual, command and reference")
        ax.set_ylim(-1.0, 1.0)
        ax.text(0.5, 0.6, f"numerically zero (|{channel}| < {np.abs(every).max():.1g} {unit}): not excited by this "
                "scenario", ha="center", transform=ax.transAxes, fontsize=_fs(9))
        return _label(fig, ax, label, unit, title, path)
    n = every.shape[1]
    if n >= _PERCENTILE_MIN_ENVS:
        lo, hi = np.percentile(every, [5.0, 95.0], axis=1)
        ax.fill_between(t, lo, hi, alpha=0.2, lw=0, label=f"5-95 % of the {n} environments")
    elif n > 1:
        ax.fill_between(t, every.min(1), every.max(1), alpha=0.2, lw=0, label=f"min-max of the {n} environments")
    ax.plot(t, every[:, env], lw=1.4, label="actual")
    if channel in ("gamma", "chi"):
        if "x1c" in result.signals:
            ax.plot(t, result.signal("x1c", channel)[:, env].numpy() * _DEG, "k:", lw=1.2, label="command")
            ax.plot(t, result.signal("ref1", channel)[:, env].numpy() * _DEG, "--", lw=1.2, label="reference")
    elif channel in ("alpha", "beta", "mu"):
        if "x2c" in result.signals:
            ax.plot(t, result.signal("x2c", channel)[:, env].numpy() * _DEG, "k:", lw=1.2, label="command")
        ax.plot(t, result.signal("x2d", channel)[:, env].numpy() * _DEG, "--", lw=1.2,
                label="reference x2d" if "x2c" in result.signals else "virtual control x2d (filtered)")
    else:
        ax.plot(t, result.signal("x3d", channel)[:, env].numpy() * _DEG, "--", lw=1.2, label="virtual control x3d")
    return _label(fig, ax, label, unit, title, path)


def _label(fig: plt.Figure, ax: plt.Axes, label: str, unit: str, title: str | None, path: Path) -> Path:
    ax.set_xlabel("time [s]")
    ax.set_ylabel(f"{label} [{unit}]")
    if title:
        ax.set_title(title, fontsize=_fs(9))
    ax.grid(alpha=0.3)
    ax.legend(fontsize=_fs(8))
    return _finish(fig, path)


_W3_OUTPUTS = (("p", "roll rate"), ("q", "pitch rate"), ("r", "yaw rate"))  # the columns of W3 (step 3's outputs)
_MAX_LEGEND_UNITS = 10  # above this (the RBF's 27 centres) the units are told apart by a colour scale, not a legend


def _weight_rows(result: SimResult, n_rows: int) -> tuple[str, list[str]]:
    """What a row of W3 is in this run (``"hidden unit"``, ``"centre"``, ``"bias"``) and one label per row: the MLP
    logs V3 (its units are labelled with their pre-activation at the trim at t = 0, which sets how much each one
    learns: the regressor S - S'a is a function of a), the RBFs do not; the adaptive bias has one row."""
    if "V3_env0" in result.signals:
        # V3's last row holds the biases: unit j's pre-activation a_j = V^T [X; 1] at the trim (X = 0), at t = 0.
        v = result.signals["V3_env0"][0, 0].double().numpy()
        bias_row = max(int(c[1:].split("_")[0]) for c in result.components["V3_env0"])
        a0 = {int(c.split("_")[1]): v[k] for k, c in enumerate(result.components["V3_env0"])
              if int(c[1:].split("_")[0]) == bias_row}
        return "hidden unit", [f"unit {j} (a = {a0[j]:+.1f} at trim)" for j in range(n_rows)]
    if n_rows == 1:
        return "bias", ["bias"]
    return "centre", [f"centre {j}" for j in range(n_rows)]


def _weights(result: SimResult, env_note: str, path: Path, title: str | None) -> Path:
    """The paper's Fig. 7, per output: one panel per output of step 3 (p, q, r; each with its own scale), one line
    per row of Ŵ3 (hidden unit or centre) in the same colour in every panel, so that a reader sees what each unit
    learns for each output. Rows: ``W3_env0`` components ``w<row>_<output>``."""
    t = result.time.numpy()
    if "W3_env0" not in result.signals:
        fig, ax = plt.subplots(figsize=(7.5, 3.6))
        ax.text(0.5, 0.5, "step 3 has no approximator (approximator=none)", ha="center", transform=ax.transAxes)
        ax.set_xlabel("time [s]")
        heading = _heading(title, f"Ŵ3 tuning weights ({env_note})")
        if heading:
            ax.set_title(heading, fontsize=_fs(9))
        return _finish(fig, path)
    w = result.signals["W3_env0"][:, 0].double().numpy()  # [T, rows * outputs]
    comps = result.components["W3_env0"]
    rows = 1 + max(int(c[1:].split("_")[0]) for c in comps)
    what, labels = _weight_rows(result, rows)
    many = rows > _MAX_LEGEND_UNITS
    colours = (plt.get_cmap("viridis")(np.linspace(0.0, 1.0, rows)) if many
               else [plt.get_cmap("tab10")(j % 10) for j in range(rows)])
    fig = plt.figure(figsize=(8.4, 7.4 if many or rows == 1 else 8.2))
    # Rows: the three outputs, then (a legend of up to _MAX_LEGEND_UNITS units) a strip for the legend, below the data;
    # columns: the panels, then (many units) the colour scale.
    grid = fig.add_gridspec(4, 2, width_ratios=(1.0, 0.025 if many else 1e-6),
                            height_ratios=(1.0, 1.0, 1.0, 0.22 if 1 < rows <= _MAX_LEGEND_UNITS else 1e-6))
    axes = [fig.add_subplot(grid[0, 0])]
    axes += [fig.add_subplot(grid[i, 0], sharex=axes[0]) for i in (1, 2)]
    for j, comp in enumerate(comps):
        row, out = (int(v) for v in comp[1:].split("_"))
        axes[out].plot(t, w[:, j], lw=1.1, color=colours[row], label=labels[row])
    for out, ax in enumerate(axes):
        name, meaning = _W3_OUTPUTS[out]
        column = w[:, [j for j, c in enumerate(comps) if c.endswith(f"_{out}")]]
        ax.set_ylabel(f"Ŵ3[·, {name}] [-]")
        ax.set_title(f"output {name} ({meaning}, column {out}): " + ("the adaptive bias" if rows == 1 else
                     f"one line per {what}"), fontsize=_fs(8))
        ax.grid(alpha=0.3)
        if np.abs(column).max() < 1e-12:
            ax.set_ylim(-1.0, 1.0)  # autoscaled, the round-off would fill the panel like a signal
            ax.text(0.5, 0.62, f"numerically zero (|Ŵ3| < {max(np.abs(column).max(), 1e-300):.1g}): output {name} "
                    "not excited", ha="center", transform=ax.transAxes, fontsize=_fs(8))
    for ax in axes[:-1]:
        ax.tick_params(labelbottom=False)
    axes[-1].set_xlabel("time [s]")
    if many:
        bar = fig.colorbar(plt.cm.ScalarMappable(norm=plt.Normalize(0, rows - 1), cmap="viridis"),
                           cax=fig.add_subplot(grid[:, 1]))
        bar.set_label(f"{what} index (0 … {rows - 1})", fontsize=_fs(8))
    elif rows > 1:
        strip = fig.add_subplot(grid[3, 0])
        strip.axis("off")
        strip.legend(*axes[0].get_legend_handles_labels(), loc="center", fontsize=_fs(7), ncol=4, frameon=False,
                     title=f"{rows} {what}s (Ŵ3 rows), the same colour in every panel", title_fontsize=_fs(7))
    heading = _heading(title, f"Ŵ3 tuning weights per output ({env_note})")
    if heading:
        fig.suptitle(heading, fontsize=_fs(9))
    return _finish(fig, path)


def _approximation(result: SimResult, path: Path, env: int, title: str | None) -> Path:
    """N_i against the true lumped uncertainty Delta_i, steps 2 and 3, component by component (environment env)."""
    fig, axes = plt.subplots(3, 2, figsize=(9.0, 6.4), sharex=True)
    t = result.time.numpy()
    for col, (i, unit) in enumerate(((2, "deg/s"), (3, "deg/s²"))):
        for row in range(3):
            ax = axes[row, col]
            if f"Delta{i}" not in result.signals:
                ax.text(0.5, 0.5, "not computed (sim.approximation_metrics=false)", ha="center", transform=ax.transAxes)
                continue
            comp = result.components[f"Delta{i}"][row]
            ax.plot(t, result.signal(f"Delta{i}", comp)[:, env].numpy() * _DEG, "k", lw=1.1, label=f"Δ{i} (true)")
            ax.plot(t, result.signal(f"N{i}", comp)[:, env].numpy() * _DEG, "--", lw=1.1, label=f"N{i} (estimate)")
            ax.set_ylabel(f"{comp} [{unit}]")
            ax.grid(alpha=0.3)
        axes[0, col].set_title(f"step {i}")
        axes[0, col].legend(fontsize=_fs(8))
    for ax in axes[-1]:
        ax.set_xlabel("time [s]")
    heading = _heading(title, f"approximators against the true lumped uncertainty (environment {env})")
    if heading:
        fig.suptitle(heading, fontsize=_fs(9))
    return _finish(fig, path)


def plot_controls(result: SimResult, path: Path, env: int = 0, title: str | None = "") -> Path:
    """Surface deflections (actual and commanded, deg) and the fuel equivalence ratio φ (the scramjet's throttle
    setting) of environment ``env``."""
    fig, axes = plt.subplots(4, 1, figsize=(8, 8.5), sharex=True)
    t = result.time.numpy()
    u = result.signal("u")[:, env].numpy()
    uc = result.signal("u_cmd")[:, env].numpy() if "u_cmd" in result.signals else None
    labels = ("δe, symmetric elevon (TEU +)", "δa, differential elevon (+ rolls left)", "δr, rudder (TEL +)")
    for i, lab in enumerate(labels):
        axes[i].plot(t, u[:, i] * _DEG, lw=1.3, label="actuator output")
        if uc is not None:
            axes[i].plot(t, uc[:, i] * _DEG, ":", lw=1.0, label="command")
        axes[i].set_ylabel(f"{lab.split(',')[0]} [deg]")
        axes[i].set_title(lab, fontsize=_fs(8))
        axes[i].legend(fontsize=_fs(7))
        _hold_round_off(axes[i], "deg")
    axes[3].plot(t, u[:, 3], lw=1.3)
    axes[3].set_ylabel("fuel equivalence ratio φ [-]")
    _hold_round_off(axes[3], "")
    axes[3].set_xlabel("time [s]")
    for ax in axes:
        ax.grid(alpha=0.3)
    if title:
        fig.suptitle(title, fontsize=_fs(9))
    return _finish(fig, path)


def _errors(result: SimResult, path: Path, env: int, title: str | None) -> Path:
    fig, ax = plt.subplots(2, 1, figsize=(8, 6), sharex=True)
    t = result.time.numpy()
    for name in ("z1", "z2"):
        if name in result.signals:
            for j, comp in enumerate(result.components[name]):
                ax[0].plot(t, result.signals[name][:, env, j].numpy() * _DEG, lw=1.1, label=f"{name}: {comp}")
    ax[0].set_ylabel("angle errors [deg]")
    for j, comp in enumerate(result.components["z3"]):
        ax[1].plot(t, result.signals["z3"][:, env, j].numpy() * _DEG, lw=1.1, label=f"z3: {comp}")
    ax[1].set_ylabel("rate errors z3 [deg/s]")
    ax[1].set_xlabel("time [s]")
    for a, unit in zip(ax, ("deg", "deg/s")):
        a.grid(alpha=0.3)
        a.legend(fontsize=_fs(7), ncol=3)
        _hold_round_off(a, unit)
    if title:
        ax[0].set_title(title, fontsize=_fs(9))
    return _finish(fig, path)


def plot_states(result: SimResult, path: Path, env: int = 0, title: str | None = "") -> Path:
    """States h, V, gamma, chi, alpha, beta, mu, p, q, r of environment ``env`` against time."""
    fig, axes = plt.subplots(5, 2, figsize=(10, 11), sharex=True)
    t = result.time.numpy()
    for ax, (name, (label, unit, k)) in zip(axes.flat, _STATE_AXES.items()):
        ax.plot(t, result.signal("x", name)[:, env].numpy() * k, lw=1.2)
        ax.set_ylabel(f"{label} [{unit}]")
        ax.grid(alpha=0.3)
        if name not in ("h", "V"):  # their magnitude would hide real motion (float32: 12 m of climb at 33.5 km)
            _hold_round_off(ax, unit)
    for ax in axes[-1]:
        ax.set_xlabel("time [s]")
    if title:
        fig.suptitle(title, fontsize=_fs(9))
    return _finish(fig, path)


_TRACKED = {"fig1_gamma": "gamma", "fig2_p": "p", "fig3_alpha": "alpha", "fig4_beta": "beta", "fig5_q": "q",
            "fig6_r": "r", "fig_mu": "mu"}  # the tracking figures (paper numbering) and their channels
_COMPANIONS = {"tracking_errors": _errors, "approximation": _approximation, "control_surfaces": plot_controls,
               "states": plot_states}
FIGURES = (*_TRACKED, "fig7_W3", *_COMPANIONS)  # what paper_figures writes, in this order
# The figures, costliest first (the ten-panel states figure the costliest, a tracking figure among the cheapest;
# docs/performance.md), so that a pool of processes drawing them ends together.
_BY_COST = ("states", "control_surfaces", "fig7_W3", "approximation", "tracking_errors", *_TRACKED)


def _figure(name: str, result: SimResult, path: Path, env: int, title: str | None) -> Path:
    """Draw figure ``name`` (one of :data:`FIGURES`) of ``result`` for environment ``env`` into ``path``; ``title``
    None: no titles."""
    if name in _TRACKED:
        return _tracking(result, _TRACKED[name], env, path, title)
    if name == "fig7_W3":
        return _weights(result, "environment 0", path, title)  # the weights are logged for environment 0
    return _COMPANIONS[name](result, path, env, title)


def paper_figures(result: SimResult, out_dir: Path, env: int = 0, title: str = "", fmt: str = "png",
                  style: FigureStyle = FigureStyle()) -> dict[str, Path]:
    """The paper's Figs. 1-7 and companions for environment ``env``, as ``fmt`` files (:data:`FORMATS`: png, pdf,
    svg, eps) in ``style``; returns {name: path}.

    fig1_gamma, fig2_p, fig3_alpha, fig4_beta, fig5_q, fig6_r, fig7_W3 (paper numbering), and
    fig_mu, tracking_errors, approximation (N_i against the true Delta_i), control_surfaces, states.
    """
    return write_figures([FigureJob(result, out_dir, title, env, fmt, style)])[0]


class FigureJob(NamedTuple):
    """The figures of one result (a run, or a grid point): :func:`paper_figures`'s arguments."""

    result: SimResult
    out_dir: Path
    title: str = ""
    env: int = 0
    fmt: str = "png"
    style: FigureStyle = FigureStyle()


def write_figures(jobs: Sequence[FigureJob], processes: int = 1) -> list[dict[str, Path]]:
    """:func:`paper_figures` of every job, drawn by up to ``processes`` processes; returns each job's {name: path}.

    More than one process (on Linux): the figures are drawn by processes forked from this one, which read the
    results from the memory they share with it (nothing is copied or pickled), a figure at a time, the costliest
    first; a grid's 72 figures take half as long on two cores (matplotlib draws under the GIL, so threads would not).
    The workers use one torch thread (a forked process must not enter the parent's OpenMP pool) and ignore SIGINT
    and SIGTERM: the run's own process decides what a signal stops (:class:`~hsuav_torch.experiment.app.StopOnSignal`);
    an error in a figure is raised here, and the figures not yet started are dropped. Elsewhere, or with one
    process, they are drawn here, job by job in the order of :data:`FIGURES`."""
    for job in jobs:
        if job.fmt not in FORMATS:
            raise ConfigError("format", job.fmt, f"one of {', '.join(FORMATS)}")
        job.out_dir.mkdir(parents=True, exist_ok=True)
    processes = min(processes, len(jobs) * len(FIGURES))
    if processes <= 1 or sys.platform != "linux":
        tasks = [(j, name) for j in range(len(jobs)) for name in FIGURES]
        paths = [_draw(task, jobs) for task in tasks]
    else:
        tasks = [(j, name) for name in _BY_COST for j in range(len(jobs))]
        pool = ProcessPoolExecutor(processes, mp_context=multiprocessing.get_context("fork"),
                                   initializer=_worker_started, initargs=(jobs,))  # forked: the jobs not pickled
        try:
            paths = list(pool.map(_draw_in_worker, tasks))
        finally:
            pool.shutdown(wait=True, cancel_futures=True)
    drawn = dict(zip(tasks, paths))
    return [{name: drawn[j, name] for name in FIGURES} for j in range(len(jobs))]


def _draw(task: tuple[int, str], jobs: Sequence[FigureJob]) -> Path:
    """Figure ``task`` = (job index, figure name) of ``jobs``."""
    j, name = task
    job = jobs[j]
    with plt.style.context(job.style.rc()):
        return _figure(name, job.result, job.out_dir / f"{name}.{job.fmt}", job.env,
                       job.title if job.style.titles else None)


def available_processes(setting: int = 0) -> int:
    """The processes to draw figures with for ``logger.figure_processes`` = ``setting``: that many, or (0) one per
    CPU this process may run on (its affinity: a cluster job's allocation, ``taskset``)."""
    if setting:
        return setting
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else 1


_WORKER_JOBS: Sequence[FigureJob] = ()  # in a figure worker: the jobs it draws from


def _worker_started(jobs: Sequence[FigureJob]) -> None:
    """A figure worker's start: its jobs, one torch thread, and the run's signals left to the run's process."""
    global _WORKER_JOBS
    _WORKER_JOBS = jobs
    torch.set_num_threads(1)
    for s in (signal.SIGINT, signal.SIGTERM):
        signal.signal(s, signal.SIG_IGN)


def _draw_in_worker(task: tuple[int, str]) -> Path:
    """:func:`_draw` in a figure worker."""
    return _draw(task, _WORKER_JOBS)


def plot_comparison(groups: dict[str, dict[str, np.ndarray]], metrics: list[str], path: Path, title: str = "") -> Path:
    """Box plots of per-environment metrics, one panel per metric, one horizontal box per group (approximator/ablation),
    the groups' labels written once, on the left (long labels such as "approximator=mlp, ablation=no_adaptation" stay
    readable), the first group on top."""
    names = list(groups)
    height = max(2.5, 0.32 * len(names) + 1.4)
    width = max(len(n) for n in names) * 0.065 + 3.0 * len(metrics)
    fig, axes = plt.subplots(1, len(metrics), figsize=(width, height), squeeze=False, sharey=True)
    for ax, m in zip(axes[0], metrics):
        data = [groups[g].get(m, np.array([np.nan])) for g in names]
        ax.boxplot([d[np.isfinite(d)] if np.isfinite(d).any() else [np.nan] for d in data], orientation="horizontal",
                   tick_labels=names)  # the shared axis shows them on the first panel only
        ax.xaxis.set_major_locator(MaxNLocator(4))
        ax.set_title(m, fontsize=_fs(9))
        ax.tick_params(axis="both", labelsize=_fs(8))
        ax.grid(alpha=0.3)
    axes[0][0].invert_yaxis()  # shared: the first group on top in every panel
    if title:
        fig.suptitle(title, fontsize=_fs(10))
    return _finish(fig, path)
