"""Figures of the modes (matplotlib, Agg backend): a root locus over a sweep with the uncertainty cloud, and the
real parts against the swept variable. The functions return figures; the caller saves them."""

from __future__ import annotations

import math
from typing import Sequence

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from .modes import MODES, ModeSet  # noqa: E402
from .report import SWEEP_VARIABLES, SweepPoint  # noqa: E402

__all__ = ["root_locus_figure", "real_parts_figure"]


def _points(ms: ModeSet, mode: str, env: int | None = None) -> np.ndarray:
    ev = ms.eigenvalues[mode].detach().cpu().numpy()
    return (ev if env is None else ev[env:env + 1]).reshape(-1)


def root_locus_figure(points: Sequence[SweepPoint], variable: str, cloud: ModeSet | None = None,
                      nominal: ModeSet | None = None, env: int = 0, title: str = "") -> plt.Figure:
    """One panel per mode (each with its own scale: the modes span five decades), the eigenvalues of environment
    ``env`` along the sweep ``points`` coloured by the swept value, the uncertainty samples ``cloud`` (every
    environment of one condition) in red, and ``nominal`` (one condition, environment 0) as a black cross. Each
    part is optional: without a sweep (``points`` empty) the figure is the eigenvalue map of the condition."""
    fig, axes = plt.subplots(2, 3, figsize=(13.5, 8.0), constrained_layout=True)
    done = [p for p in points if p.modes is not None]
    values = np.array([p.value for p in done])
    norm = matplotlib.colors.Normalize(values.min(), values.max()) if len(values) else None
    cmap = matplotlib.colormaps["viridis"]
    for ax, (mode, spec) in zip(axes.flat, MODES.items()):
        if cloud is not None:
            z = _points(cloud, mode)
            ax.scatter(z.real, z.imag, s=10, c="tab:red", alpha=0.45, linewidths=0, zorder=3.5,
                       label=f"{cloud.batch_size} uncertainty samples, default condition")
        for k in range(spec.count):
            z = np.array([complex(p.modes.eigenvalues[mode][env, k]) for p in done])
            if len(z):
                ax.plot(z.real, z.imag, "-", color="0.3", lw=0.8, zorder=2)
                sc = ax.scatter(z.real, z.imag, c=values, cmap=cmap, norm=norm, s=28, zorder=3, edgecolors="k",
                                linewidths=0.3)
        if nominal is not None:
            z = _points(nominal, mode, 0)
            ax.scatter(z.real, z.imag, marker="x", c="k", s=60, zorder=4, label="nominal, default condition")
        ax.axvline(0.0, color="r", lw=0.8, ls=":")
        ax.axhline(0.0, color="0.5", lw=0.5)
        ax.set_xlabel("Re λ [s⁻¹]")
        ax.set_ylabel("Im λ [rad/s]")
        real = (all(np.all(np.asarray([complex(p.modes.eigenvalues[mode][env, k]) for p in done]).imag == 0)
                    for k in range(spec.count)) and (cloud is None or np.all(_points(cloud, mode).imag == 0))
                and (nominal is None or np.all(_points(nominal, mode, 0).imag == 0)))
        ax.set_title(spec.label + (" (real roots)" if real else ""))
        if real:
            ax.set_ylim(-1.0, 1.0)
            ax.set_yticks([0.0])
        ax.ticklabel_format(style="sci", scilimits=(-3, 3), axis="both")
        ax.grid(True, lw=0.3)
    if len(values):
        unit = SWEEP_VARIABLES[variable][2]
        fig.colorbar(sc, ax=axes, shrink=0.6, label=f"{variable} [{unit}]")
    handles, labels = axes.flat[0].get_legend_handles_labels()
    if handles:
        axes.flat[0].legend(handles, labels, loc="upper center", fontsize=8)
    fig.suptitle(title or f"Open-loop eigenvalues over {variable} (root locus)")
    return fig


def real_parts_figure(points: Sequence[SweepPoint], variable: str, against: str = "value",
                      title: str = "") -> plt.Figure:
    """Re λ of every root against the swept variable (``against="value"``) or the trim angle of attack
    (``"alpha"``, deg), one panel per mode; the band is the range over the environments of each point."""
    fig, axes = plt.subplots(2, 3, figsize=(13.5, 7.5), constrained_layout=True, sharex=True)
    done = [p for p in points if p.modes is not None]
    if against == "alpha":
        x = np.array([math.degrees(float(p.alpha[0])) for p in done])
        xlabel = "trim angle of attack α [deg]"
    else:
        x = np.array([p.value for p in done])
        xlabel = f"{variable} [{SWEEP_VARIABLES[variable][2]}]"
    for ax, (mode, spec) in zip(axes.flat, MODES.items()):
        for k in range(spec.count):
            re = np.array([p.modes.eigenvalues[mode][:, k].real.cpu().numpy() for p in done])  # [P, B]
            pair = k == 1 and all(bool((p.modes.eigenvalues[mode][:, 1].imag != 0).all()) for p in done)
            if not len(re) or pair:  # root b of a conjugate pair: the same real part
                continue
            osc = all(bool((p.modes.eigenvalues[mode][:, 0].imag != 0).all()) for p in done)
            label = None if spec.count == 1 else ("conjugate pair" if osc and k == 0 else f"root {'ab'[k]}")
            line, = ax.plot(x, re[:, 0], "o-", ms=3, label=label)
            if re.shape[1] > 1:
                ax.fill_between(x, re.min(1), re.max(1), color=line.get_color(), alpha=0.2, lw=0)
        ax.axhline(0.0, color="r", lw=0.8, ls=":")
        ax.set_title(spec.label)
        ax.set_xlabel(xlabel)
        ax.set_ylabel("Re λ [s⁻¹]  (> 0: unstable)")
        ax.ticklabel_format(style="sci", scilimits=(-3, 3), axis="y")
        ax.grid(True, lw=0.3)
        if spec.count == 2:
            ax.legend(fontsize=8)
    fig.suptitle(title or f"Real parts of the open-loop eigenvalues over {variable}")
    return fig
