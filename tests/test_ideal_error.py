"""The ideal approximation error eps* (hsuav_torch.analysis.ideal_error): zero on a Delta the architecture spans, the
known residual on one outside its span, the excitation of a constructed regressor, and one short closed loop end to
end. Every expected value is computed here by hand, not by the module."""

from __future__ import annotations

import math

import pytest
import torch

from hsuav_torch.analysis.ideal_error import LoopSamples, excitation, ideal_error, ideal_error_of_config, regressor
from hsuav_torch.approximators import MLP, RBF, AdaptiveBias
from hsuav_torch.errors import ConfigError
from hsuav_torch.experiment.config import ExperimentConfig

T, B = 200, 3


def _gen() -> torch.Generator:
    """A fresh generator per test, so that every test draws the same numbers alone or in the suite."""
    return torch.Generator().manual_seed(7)


def _inputs(gen: torch.Generator, n_in: int = 3) -> torch.Tensor:
    """X [T, B, n_in] uniform in [-1, 1]."""
    return 2.0 * torch.rand(T, B, n_in, generator=gen, dtype=torch.float64) - 1.0


def _samples(X: torch.Tensor, delta: torch.Tensor, N: torch.Tensor | None = None,
             valid: torch.Tensor | None = None) -> LoopSamples:
    return LoopSamples(X, delta, torch.zeros_like(delta) if N is None else N,
                       torch.ones(X.shape[:2], dtype=torch.bool) if valid is None else valid)


def test_bias_fits_a_constant_exactly_and_leaves_a_zero_mean_sine() -> None:
    """Delta = c_b + a_b sin(2 pi k / 20) (T = 200: ten whole periods, mean zero): the best constant is c_b and the
    residual the sine, of RMS a_b / sqrt 2 (sum of sin^2 over whole periods = T / 2). Per channel and overall:
    sqrt(sum_b a_b^2 / (2 B)) per channel, and the norm over both channels."""
    c = torch.tensor([[0.3, -1.0], [2.0, 0.5], [-0.7, 0.1]], dtype=torch.float64)  # [B, 2]
    a = torch.tensor([[0.2, 0.0], [0.0, 0.4], [0.6, 0.3]], dtype=torch.float64)
    s = torch.sin(2 * math.pi * torch.arange(T, dtype=torch.float64) / 20).view(T, 1, 1)
    gen = _gen()
    X = _inputs(gen)
    bias = AdaptiveBias(3, 2, B)
    exact = ideal_error(bias, _samples(X, c.expand(T, B, 2).clone()))
    assert exact.fit == "linear" and exact.eps_star_all < 1e-12
    r = ideal_error(bias, _samples(X, c + a * s))
    by_hand = (a.pow(2).sum(0) / (2 * B)).sqrt()
    torch.testing.assert_close(r.eps_star, by_hand, rtol=1e-10, atol=1e-14)
    assert r.eps_star_all == pytest.approx(math.sqrt(a.pow(2).sum() / (2 * B)), rel=1e-10)
    torch.testing.assert_close(r.eps_star_env, (a.pow(2).sum(1) / 2).sqrt(), rtol=1e-10, atol=1e-14)
    torch.testing.assert_close(r.lambda_min, torch.ones(B, dtype=torch.float64))  # S = 1: S S^T = 1
    # RMS(Delta) beside it, by hand
    assert r.delta_rms_all == pytest.approx(math.sqrt(float((c + a * s).pow(2).sum()) / (T * B)), rel=1e-12)


def _rbf_basis_by_hand(X: torch.Tensor, per_dim: int, width: float) -> torch.Tensor:
    """exp(-|X - c|^2 / w^2) [T, B, per_dim^n] at centres on the grid of per_dim points over [-1, 1] per input."""
    axis = [-1.0 + 2.0 * i / (per_dim - 1) for i in range(per_dim)]
    centres = torch.tensor([[x, y, z] for x in axis for y in axis for z in axis], dtype=torch.float64)
    return torch.exp(-(X.unsqueeze(-2) - centres).pow(2).sum(-1) / width**2)


def test_rbf_fits_its_own_span_to_round_off() -> None:
    """Delta = W^T S(X) with random W [B, 27, 3] and S computed here: eps* ~ 0 (every one of the 27 basis functions
    is needed: a fit that skipped one would leave its share)."""
    gen = _gen()
    X = _inputs(gen)
    S = _rbf_basis_by_hand(X, 3, 1.0)
    W = torch.randn(B, 27, 3, generator=gen, dtype=torch.float64)
    delta = torch.einsum("tbc,bco->tbo", S, W)
    rbf = RBF(3, 3, B, centres_per_dim=3, width=1.0)
    torch.testing.assert_close(regressor(rbf, rbf.adapted(), X), S, rtol=1e-12, atol=1e-14)
    r = ideal_error(rbf, _samples(X, delta))
    assert r.fit == "linear" and r.ratio < 1e-9


def test_rbf_leaves_what_is_orthogonal_to_its_span() -> None:
    """Delta = W^T S + e, e orthogonal to the 27 columns of each environment's S (projected out by hand): the residual
    is e exactly, eps* = RMS(e)."""
    gen = _gen()
    X = _inputs(gen)
    S = _rbf_basis_by_hand(X, 3, 1.0)
    W = torch.randn(B, 27, 2, generator=gen, dtype=torch.float64)
    e = torch.randn(T, B, 2, generator=gen, dtype=torch.float64)
    A = S.transpose(0, 1)  # [B, T, 27]
    q, _ = torch.linalg.qr(A)
    e = e - (q @ (q.transpose(1, 2) @ e.transpose(0, 1))).transpose(0, 1)  # orthogonal to span(S) per environment
    r = ideal_error(RBF(3, 2, B), _samples(X, torch.einsum("tbc,bco->tbo", S, W) + e))
    assert r.eps_star_all == pytest.approx(math.sqrt(float(e.pow(2).sum()) / (T * B)), rel=1e-8)


def _sigmoid_mlp(X: torch.Tensor, V: torch.Tensor, W: torch.Tensor) -> torch.Tensor:
    """W^T sigmoid(V^T [X; 1]) [T, B, n_out] for V [B, n_in + 1, n_h], W [B, n_h, n_out], by hand."""
    xb = torch.cat((X, torch.ones(*X.shape[:2], 1, dtype=X.dtype)), -1)
    return torch.einsum("tbh,bho->tbo", torch.sigmoid(torch.einsum("tbi,bih->tbh", xb, V)), W)


def test_mlp_fits_an_mlp_from_a_start_near_it() -> None:
    """Delta from an MLP with known V*, W* (8 hidden units); the approximator starts at V* + 0.1 noise: the least
    squares W at that start leaves ~0.7 % of RMS(Delta), L-BFGS on V (W by least squares at every step, 100
    iterations) brings eps*/RMS(Delta) below 1e-4 (measured: 3.6e-5; 2e-5 after 500 iterations). Not to round-off:
    the sigmoid network's fit is ill-conditioned and L-BFGS converges slowly on it, so this is the fit's tolerance."""
    gen = _gen()
    X = _inputs(gen)
    mlp = MLP(3, 3, B, hidden=8)
    V_star = mlp.V_init.expand(B, -1, -1) + 0.5 * torch.randn(B, 4, 8, generator=gen, dtype=torch.float64)
    W_star = torch.randn(B, 8, 3, generator=gen, dtype=torch.float64)
    delta = _sigmoid_mlp(X, V_star, W_star)
    start = {"V": V_star + 0.1 * torch.randn(B, 4, 8, generator=gen, dtype=torch.float64),
             "W": torch.zeros(B, 8, 3, dtype=torch.float64)}
    r = ideal_error(mlp, _samples(X, delta), start, max_iter=100)
    assert r.fit == "nonlinear"
    assert r.eps_linear_all / r.delta_rms_all > 1e-3  # V off V*: the fixed-V fit cannot reach it
    assert r.ratio < 1e-4 and r.ratio < r.eps_linear_all / r.delta_rms_all / 50
    linear = ideal_error(mlp, _samples(X, delta), start, fit="linear")
    assert linear.eps_star_all == pytest.approx(r.eps_linear_all) and linear.ratio > 50 * r.ratio


def test_excitation_of_a_constructed_regressor() -> None:
    """S_t = [2 cos(w t), 0.5 sin(w t), 3] over whole periods: (1/T) sum S S^T = diag(2, 1/8, 9), so lambda_min =
    1/8; a constant S (the third column alone, twice) has lambda_min 0; an environment without samples is NaN."""
    k = torch.arange(T, dtype=torch.float64)
    w = 2 * math.pi / 20
    S = torch.stack((2 * torch.cos(w * k), 0.5 * torch.sin(w * k), torch.full_like(k, 3.0)), -1)
    S = S.unsqueeze(1).expand(T, B, 3).clone()
    valid = torch.ones(T, B, dtype=torch.bool)
    valid[:, 2] = False
    lam = excitation(S, valid)
    torch.testing.assert_close(lam[:2], torch.full((2,), 1 / 8, dtype=torch.float64), rtol=1e-10, atol=1e-12)
    assert math.isnan(lam[2])
    flat = excitation(S[..., [2, 2]])
    torch.testing.assert_close(flat, torch.zeros(B, dtype=torch.float64), rtol=0, atol=1e-12)


def test_the_adaptive_error_and_the_valid_samples() -> None:
    """RMS(N - Delta) over the valid samples only: N - Delta = 1 on the valid ones, 100 on the others (ignored)."""
    gen = _gen()
    X = _inputs(gen)
    delta = torch.randn(T, B, 2, generator=gen, dtype=torch.float64)
    valid = torch.ones(T, B, dtype=torch.bool)
    valid[T // 2:, 0] = False  # environment 0 diverged half-way
    N = delta + torch.where(valid.unsqueeze(-1), 1.0, 100.0)
    r = ideal_error(AdaptiveBias(3, 2, B), _samples(X, delta, N, valid))
    torch.testing.assert_close(r.adaptive_rms, torch.ones(2, dtype=torch.float64))
    assert r.adaptive_rms_all == pytest.approx(math.sqrt(2.0)) and r.n_samples == int(valid.sum())


def test_a_linear_fit_of_an_output_that_is_not_linear_in_w_is_refused() -> None:
    class Offset(AdaptiveBias):
        def output(self, weights, X):
            return super().output(weights, X) + 1.0

    with pytest.raises(ConfigError, match="linear in W"):
        ideal_error(Offset(3, 1, B), _samples(_inputs(_gen()), torch.zeros(T, B, 1, dtype=torch.float64)))


def test_a_short_closed_loop_end_to_end() -> None:
    """Two vehicles, 0.4 s of the manoeuvre with the bias: both steps sampled; the bias's least-squares constant is
    never worse than N = 0, and the samples are the run's periods."""
    cfg = ExperimentConfig()
    cfg.sim.batch_size, cfg.sim.duration, cfg.sim.log_dt = 2, 0.4, 0.0
    cfg.uncertainty.ranges = {"aero": 0.2, "mass": 0.1, "inertia": 0.1}
    for loop in ("loop1", "loop2", "loop3"):
        getattr(cfg.approximator, loop).kind = "bias"
    res = ideal_error_of_config(cfg, every=5)
    for loop in ("loop2", "loop3"):
        r = res[loop]
        assert r.n_samples == 2 * 40 and r.fit == "linear"  # 200 periods, every 5th
        assert 0.0 <= r.eps_star_all <= r.delta_rms_all and r.delta_rms_all > 0
        torch.testing.assert_close(r.lambda_min, torch.ones(2, dtype=torch.float64))
