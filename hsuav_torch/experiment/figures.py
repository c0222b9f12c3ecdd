"""Figures of a run as PNG files (matplotlib, Agg backend), labelled with units."""

from __future__ import annotations

import math
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from ..sim.result import SimResult  # noqa: E402

__all__ = ["plot_states", "plot_inputs"]

_DEG = 180.0 / math.pi
# signal component -> (label, unit, scale from SI)
_STATE_AXES = {
    "h": ("altitude h", "km", 1e-3), "V": ("speed V", "m/s", 1.0), "gamma": ("flight-path angle γ", "deg", _DEG),
    "chi": ("heading χ", "deg", _DEG), "alpha": ("angle of attack α", "deg", _DEG),
    "beta": ("sideslip β", "deg", _DEG), "mu": ("velocity bank μ", "deg", _DEG),
    "p": ("roll rate p", "deg/s", _DEG), "q": ("pitch rate q", "deg/s", _DEG), "r": ("yaw rate r", "deg/s", _DEG),
}


def _finish(fig: plt.Figure, path: Path) -> Path:
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_states(result: SimResult, path: Path, env: int = 0, title: str = "") -> Path:
    """States h, V, gamma, chi, alpha, beta, mu, p, q, r of environment ``env`` against time; returns ``path``."""
    fig, axes = plt.subplots(5, 2, figsize=(10, 11), sharex=True)
    t = result.time.numpy()
    for ax, (name, (label, unit, k)) in zip(axes.flat, _STATE_AXES.items()):
        ax.plot(t, result.signal("x", name)[:, env].numpy() * k, lw=1.2)
        ax.set_ylabel(f"{label} [{unit}]")
        ax.grid(alpha=0.3)
    for ax in axes[-1]:
        ax.set_xlabel("time [s]")
    if title:
        fig.suptitle(title)
    return _finish(fig, path)


def plot_inputs(result: SimResult, path: Path, env: int = 0, title: str = "") -> Path:
    """Surface deflections (deg) and throttle of environment ``env``; returns ``path``."""
    fig, axes = plt.subplots(2, 1, figsize=(9, 6), sharex=True)
    t = result.time.numpy()
    u = result.signal("u")[:, env].numpy()
    for i, lab in enumerate(("δe (symmetric elevon, TEU+)", "δa (differential, + rolls left)",
                             "δr (rudder, TEL+)")):
        axes[0].plot(t, u[:, i] * _DEG, label=lab, lw=1.2)
    axes[0].set_ylabel("deflection [deg]")
    axes[0].legend(fontsize=8)
    axes[1].plot(t, u[:, 3], lw=1.2)
    axes[1].set_ylabel("throttle φ [-]")
    axes[1].set_xlabel("time [s]")
    for ax in axes:
        ax.grid(alpha=0.3)
    if title:
        fig.suptitle(title)
    return _finish(fig, path)
