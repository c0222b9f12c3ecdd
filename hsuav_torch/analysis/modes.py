"""The winged-cone's modes: eigenvalues of the linearised plant, classified by participation factors.

The 12-state model is first reduced to the 9 states that carry dynamics, ``h, V, gamma, alpha, beta, mu, p, q, r``:
``x_north``, ``x_east`` and ``chi`` feed back into nothing (flat Earth, aerodynamics independent of heading and
position), so they only add three eigenvalues 0 (a defective block: the positions integrate the heading) and are
reported as neutral, not as modes.

Classification. For eigenvalue i with right eigenvector r_i and left eigenvector l_i (rows of R^-1), the
participation of state k is p_ki = |l_ik r_ki| / sum_k |l_ik r_ki| (Perez-Arriaga, Verghese & Schweppe 1982). It
does not depend on the states' units or scales (a diagonal rescaling of the states leaves every l_ik r_ki
unchanged), so no choice of scale enters. Each mode of :data:`MODES` owns a set of characteristic states, and the
sets partition the 9 states: short period {alpha, q}, phugoid {gamma}, height {h, V}, Dutch roll {beta, r}, roll
{p}, spiral {mu}. Every assignment of the 9 eigenvalues to the modes that gives each mode its number of eigenvalues
(2, 2, 1, 2, 1, 1) and keeps each complex-conjugate pair in one mode is scored by the participation that the
eigenvalues have in their own mode's states; the best one is taken. A short period or Dutch roll that has split
into two real roots (the open-loop winged-cone's, one unstable) is classified like an oscillatory one.

Why these sets. At Mach 15 the phugoid is an oscillation of flight path and altitude through the density gradient
(its frequency is close to sqrt(g/H_rho + 2 g^2/V^2)); the slow real root beside it, the height mode, lives in V
and h. Flight path gamma takes part in the phugoid whichever of V or h exchanges energy with it, and hardly in the
height mode, so gamma alone marks the phugoid.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache
from typing import Sequence

import numpy as np
import torch
from torch import Tensor

from .linearize import NEUTRAL_STATES, LinearizationError, LinearModel

__all__ = ["MODES", "ModeSpec", "Root", "ModeSet", "modes", "REDUCED_STATES"]


@dataclass(frozen=True)
class ModeSpec:
    """A mode: its label, its characteristic states and how many eigenvalues it has."""

    label: str
    states: tuple[str, ...]
    count: int


# The registry of modes, in report order; the states of the modes partition REDUCED_STATES.
MODES: dict[str, ModeSpec] = {
    "short_period": ModeSpec("short period", ("alpha", "q"), 2),
    "phugoid": ModeSpec("phugoid", ("gamma",), 2),
    "height": ModeSpec("height mode", ("h", "V"), 1),
    "dutch_roll": ModeSpec("Dutch roll", ("beta", "r"), 2),
    "roll": ModeSpec("roll subsidence", ("p",), 1),
    "spiral": ModeSpec("spiral", ("mu",), 1),
}
REDUCED_STATES = ("h", "V", "gamma", "alpha", "beta", "mu", "p", "q", "r")
# The residual of these states' rates must vanish at an equilibrium; h is left out (a climbing trim is
# quasi-steady: h changes at V sin gamma), as are the neutral states.
_EQUILIBRIUM_STATES = ("V", "gamma", "alpha", "beta", "mu", "p", "q", "r")


@dataclass(frozen=True)
class Root:
    """One eigenvalue of a mode, with what a report says about it.

    Attributes
    ----------
    mode : str, a key of :data:`MODES`.  index : int, 0 or 1 within the mode (a conjugate pair: 0 has Im > 0; two
        real roots: 0 is the larger).
    eigenvalue : complex, s^-1.
    participation : dict of state name to float, the participation factors (summing to 1).
    """

    mode: str
    index: int
    eigenvalue: complex
    participation: dict[str, float]

    @property
    def oscillatory(self) -> bool:
        """True for one of a complex-conjugate pair."""
        return self.eigenvalue.imag != 0.0

    @property
    def natural_frequency(self) -> float:
        """omega_n = |lambda|, rad/s (python-control's ``damp`` convention, real roots included)."""
        return abs(self.eigenvalue)

    @property
    def damping(self) -> float:
        """zeta = -Re(lambda) / |lambda| (-1 or +1 for a real root, < 0 for an unstable one)."""
        w = abs(self.eigenvalue)
        return -self.eigenvalue.real / w if w > 0 else math.nan

    @property
    def period(self) -> float:
        """2 pi / |Im(lambda)|, s (nan for a real root)."""
        return 2 * math.pi / abs(self.eigenvalue.imag) if self.oscillatory else math.nan

    @property
    def time_to_double(self) -> float:
        """ln 2 / Re(lambda), s, for a growing root (Re > 0); nan otherwise."""
        return math.log(2) / self.eigenvalue.real if self.eigenvalue.real > 0 else math.nan

    @property
    def time_to_half(self) -> float:
        """ln 2 / -Re(lambda), s, for a decaying root (Re < 0); nan otherwise."""
        return math.log(2) / -self.eigenvalue.real if self.eigenvalue.real < 0 else math.nan

    @property
    def purity(self) -> float:
        """The participation of the mode's own characteristic states (1: a pure mode)."""
        return sum(self.participation[s] for s in MODES[self.mode].states)

    def dominant(self, threshold: float = 0.1) -> list[tuple[str, float]]:
        """The states whose participation is at least ``threshold``, largest first."""
        items = sorted(self.participation.items(), key=lambda kv: -kv[1])
        return [(k, v) for k, v in items if v >= threshold] or items[:1]


@dataclass(frozen=True)
class ModeSet:
    """The classified modes of B environments.

    Attributes
    ----------
    eigenvalues : dict mode -> Tensor [B, count] complex128 (s^-1), ordered as :class:`Root` says.
    participation : dict mode -> Tensor [B, count, 9], over :attr:`states`.
    states : the reduced states (:data:`REDUCED_STATES`).
    neutral_states : the states left out (eigenvalue 0 each): ``x_north``, ``x_east``, ``chi``.
    score : Tensor [B], the mean purity of the chosen assignment (1: every eigenvalue lives in its mode's states).
    """

    eigenvalues: dict[str, Tensor]
    participation: dict[str, Tensor]
    states: tuple[str, ...]
    neutral_states: tuple[str, ...]
    score: Tensor

    @property
    def batch_size(self) -> int:
        """The number of environments B."""
        return next(iter(self.eigenvalues.values())).shape[0]

    def roots(self, env: int = 0) -> list[Root]:
        """Every root of environment ``env``, mode by mode (the order of :data:`MODES`)."""
        out = []
        for mode, ev in self.eigenvalues.items():
            for k in range(ev.shape[1]):
                part = self.participation[mode][env, k]
                out.append(Root(mode, k, complex(ev[env, k]), {s: float(part[i]) for i, s in enumerate(self.states)}))
        return out


def _multiset_permutations(counts: Sequence[int]) -> np.ndarray:
    """Every distinct sequence with ``counts[m]`` copies of label m, as an int array [N, sum(counts)]."""
    out: list[tuple[int, ...]] = []
    left = list(counts)
    seq: list[int] = []

    def rec() -> None:
        if len(seq) == sum(counts):
            out.append(tuple(seq))
            return
        for m in range(len(left)):
            if left[m]:
                left[m] -= 1
                seq.append(m)
                rec()
                seq.pop()
                left[m] += 1

    rec()
    return np.asarray(out, dtype=np.int64)


@lru_cache(maxsize=None)
def _labelings(counts: tuple[int, ...]) -> np.ndarray:
    return _multiset_permutations(counts)


def _conjugate_partner(ev: np.ndarray) -> np.ndarray:
    """For each eigenvalue, the index of its complex conjugate (itself for a real one)."""
    partner = np.arange(len(ev))
    free = set(int(i) for i in np.nonzero(ev.imag != 0)[0])
    for i in sorted(free):
        if i not in free:
            continue
        free.discard(i)
        cands = [j for j in free if ev[j].imag * ev[i].imag < 0]
        j = min(cands, key=lambda j: abs(ev[j] - np.conj(ev[i])))
        free.discard(j)
        partner[i], partner[j] = j, i
    return partner


def _assign(ev: np.ndarray, part: np.ndarray, state_names: Sequence[str]) -> tuple[np.ndarray, float]:
    """The mode index of every eigenvalue (the best assignment, module docstring) and its mean purity."""
    specs = list(MODES.values())
    # score[i, m]: participation of eigenvalue i in the states of mode m
    cols = [[state_names.index(s) for s in spec.states] for spec in specs]
    score = np.stack([part[:, c].sum(-1) for c in cols], -1)
    labels = _labelings(tuple(spec.count for spec in specs))
    partner = _conjugate_partner(ev)
    valid = np.all(labels == labels[:, partner], axis=1)
    total = score[np.arange(len(ev)), labels].sum(-1)
    total[~valid] = -np.inf
    best = int(np.argmax(total))
    return labels[best], float(total[best]) / len(ev)


def _check_equilibrium(model: LinearModel, tol: float) -> None:
    names = list(model.state_names)
    idx = [names.index(s) for s in _EQUILIBRIUM_STATES]
    res = model.xdot0[:, idx].abs()
    bad = res > tol
    if bool(bad.any()):
        e, k = (int(v) for v in torch.nonzero(bad)[0])
        raise LinearizationError(
            f"environment {e} is not at an equilibrium: |d{_EQUILIBRIUM_STATES[k]}/dt| = {float(res[e, k]):.3e} "
            f"(> {tol:g}, SI units) at the linearisation point, and modes are defined about a trim. Linearise at a "
            f"trim (linearize(plant) trims first), or pass check_equilibrium=False for the eigenvalues of the "
            f"frozen point")


def modes(model: LinearModel, check_equilibrium: bool = True, tol: float = 1e-6,
          max_condition: float = 1e10) -> ModeSet:
    """Eigenvalues of every environment's linear model, classified into the six rigid-body modes.

    Parameters
    ----------
    model : LinearModel from :func:`~hsuav_torch.analysis.linearize` (its 12 states; the neutral ones are
        dropped here, see the module docstring).
    check_equilibrium : bool, raise unless the point is a trim (the rates of V, gamma, alpha, beta, mu, p, q, r
        within ``tol``; h is left out so a climbing trim passes).
    tol : float, SI units (m/s^2, rad/s, rad/s^2).
    max_condition : float, the largest condition number of the eigenvector matrix accepted: above it two
        eigenvalues are (nearly) repeated with one eigenvector, participation is undefined, and
        :class:`LinearizationError` is raised.

    Returns
    -------
    ModeSet
    """
    if check_equilibrium:
        _check_equilibrium(model, tol)
    red = model.reduced([s for s in REDUCED_STATES])
    A = red.A
    ev, R = torch.linalg.eig(A)
    cond = torch.linalg.cond(R)
    bad = ~(cond < max_condition)
    if bool(bad.any()):
        e = int(torch.nonzero(bad)[0])
        raise LinearizationError(
            f"the eigenvectors of environment {e} are numerically dependent (condition number {float(cond[e]):.3g} "
            f"> {max_condition:g}): A has a (nearly) repeated eigenvalue with a single eigenvector "
            f"({', '.join(f'{complex(v):.4g}' for v in ev[e])}), so its modes cannot be separated. Linearise at a "
            f"nearby condition (another Mach number or altitude)")
    L = torch.linalg.inv(R)
    p = (L.transpose(-1, -2) * R).abs()  # p[b, k, i] = |l_ik r_ki|
    p = p / p.sum(-2, keepdim=True)
    ev_np, p_np = ev.cpu().numpy(), p.cpu().numpy()
    B = A.shape[0]
    out_ev = {m: torch.empty(B, s.count, dtype=ev.dtype) for m, s in MODES.items()}
    out_p = {m: torch.empty(B, s.count, len(REDUCED_STATES), dtype=p.dtype) for m, s in MODES.items()}
    score = torch.empty(B, dtype=torch.float64)
    for b in range(B):
        lab, score[b] = _assign(ev_np[b], p_np[b].T, REDUCED_STATES)
        for m_i, (name, spec) in enumerate(MODES.items()):
            idx = np.nonzero(lab == m_i)[0]
            # a pair: Im > 0 first; real roots: the larger first
            idx = sorted(idx, key=lambda i: (-ev_np[b, i].imag, -ev_np[b, i].real) if ev_np[b, i].imag != 0
                         else (0.0, -ev_np[b, i].real))
            out_ev[name][b] = ev[b, idx].cpu()
            out_p[name][b] = p[b, :, idx].T.cpu()
    dev = A.device
    return ModeSet({k: v.to(dev) for k, v in out_ev.items()}, {k: v.to(dev) for k, v in out_p.items()},
                   REDUCED_STATES, tuple(s for s in model.state_names if s in NEUTRAL_STATES), score.to(dev))
