"""Adaptation gains matched by construction across architectures, for the benchmark's ``matched`` ranking.

An architecture's adaptation rate in step i is Gamma_w |S(X)|^2 (the law W_dot = Gamma_w (S z^T - sigma W) moves
N = W^T S by Gamma_w |S|^2 z per unit error), so two architectures with the same Gamma_w but regressors of different
size adapt at different rates, and a ranking by tracking error then ranks loop gains. Matched: in every step, every
adaptation gain of the architecture (Gamma_w, and Gamma_v, Gamma_c, Gamma_s where it has them) is scaled by

    kappa = Gamma_w,ref / (Gamma_w |S(0)|^2),

so that Gamma_w |S(0)|^2 equals the reference's Gamma_w |S_ref(0)|^2 at X = 0 (the scaled inputs' centre, the trim;
the reference is the adaptive bias, |S| = 1), and its robust term's gain at X = 0 (v = k z, k read from the
architecture's own ``robust``) is set to the reference's by eta (eta' = eta k / k_ref). The leakages sigma are kept:
the leakage rate Gamma sigma scales with the gain, as it does when a user raises Gamma.

Chosen over the normalised law (Gamma / (1 + |S|^2), ``ablation=normalized``) because it matches the rate exactly at
the trim (the normalised law's Gamma |S|^2 / (1 + |S|^2) is Gamma / 2 for the bias and ~0.7 Gamma for the RBF and the
MLP) and because gains are tensors of the compiled period, not its structure: the matched runs reuse every
architecture's compiled graph. S is read by autograd (:func:`~hsuav_torch.analysis.ideal_error.regressor`), so any
architecture whose output is linear in a weight W is matched; one that has none (``min_learning``'s scalar theta) is
left at its own gains and the report says so.
"""

from __future__ import annotations

import math
from typing import Any

import torch

from ..approximators import APPROXIMATOR_PARAMETERS
from ..control.dsc import LOOP_OUTPUTS
from ..errors import ConfigError
from .instantiate import approximator_arguments, build_approximators
from .plan import to_schema

__all__ = ["GAINS", "TrimGains", "trim_gains", "matched_overrides"]

GAINS = tuple(k for k in APPROXIMATOR_PARAMETERS if k.startswith("gamma_"))  # the adaptation gains


class TrimGains(dict):
    """Per loop: ``{"gamma_w", "s2" (|S(0)|^2, mean over the environments; None where the output has no linear W),
    "robust" (the robust term's gain at X = 0, z = 1), "eta", "gains" ({name: value} of the class's GAINS)}``."""


def trim_gains(cfg: Any) -> TrimGains:
    """The step gains of the config ``cfg``'s approximators at X = 0 (built as a run builds them, seed ``cfg.seed``,
    ``sim.batch_size`` environments), per loop with an adaptive approximator."""
    from ..analysis.ideal_error import regressor

    cfg = to_schema(cfg)
    loops = {loop: getattr(cfg.approximator, loop) for loop in LOOP_OUTPUTS}
    approx = build_approximators(loops, cfg.sim.batch_size, cfg.seed, torch.float64, torch.device("cpu"))
    out = TrimGains()
    for loop, a in approx.items():
        _, kw = approximator_arguments(loops[loop], cfg.seed, f"approximator.{loop}")
        gains = {k: float(kw[k]) for k in GAINS if k in kw}
        if not gains or not a._gains():
            continue
        B = a.batch_size
        weights = a.adapted()
        X = torch.zeros(1, B, a.n_in, dtype=torch.float64)
        try:
            s2 = float(regressor(a, weights, X).pow(2).sum(-1).mean())
        except ConfigError:  # no output linear in W: not matched on the rate
            s2 = None
        with torch.no_grad():
            k = a.robust(weights, X[0], torch.ones(B, a.n_out, dtype=torch.float64))[:, 0]
        out[loop] = {"gamma_w": gains.get("gamma_w"), "s2": s2, "robust": float(k.mean()),
                     "eta": float(kw.get("eta", 1.0)), "gains": gains}
    return out


def matched_overrides(cfg: Any, reference: Any) -> list[str]:
    """Hydra overrides that match ``cfg``'s adaptation and robust gains to ``reference``'s (both composed configs of
    the same case; the module docstring says how): ``approximator.<loop>.<gain>=<value>`` per loop that both adapt.
    A loop without a linear output weight keeps its adaptation gains (its robust gain is still matched)."""
    mine, ref = trim_gains(cfg), trim_gains(reference)
    out = []
    for loop, g in mine.items():
        r = ref.get(loop)
        if r is None or r["s2"] is None or not r["gamma_w"]:
            continue
        if g["s2"] is not None and g["gamma_w"]:
            kappa = r["gamma_w"] * r["s2"] / (g["gamma_w"] * g["s2"])
            out += [f"approximator.{loop}.{name}={value * kappa:.6g}" for name, value in g["gains"].items()]
        ratio = g["robust"] / r["robust"] if r["robust"] > 0 else math.nan
        if math.isfinite(ratio) and ratio > 0 and abs(ratio - 1.0) > 1e-9:  # the same robust gain: eta as it is
            out.append(f"approximator.{loop}.eta={g['eta'] * ratio:.6g}")
    return out
