"""Adaptive laws against hand-computed one-step updates; sigma-decay; robust terms; no autograd; batching."""

from __future__ import annotations

import math

import pytest
import torch

from hsuav_torch.approximators import APPROXIMATORS, MLP, RBF, AdaptiveBias, FullyTunedRBF, Zero, get_approximator
from hsuav_torch.errors import ConfigError

DT, GW, GV, SW, SV = 0.002, 10.0, 2.0, 0.05, 0.03


def _sig(v: float) -> float:
    return 1.0 / (1.0 + math.exp(-v))


def test_rbf_one_step_by_hand() -> None:
    net = RBF(1, 1, 1, centres_per_dim=2, width=0.8, gamma_w=GW, sigma_w=SW)
    net.W[0, :, 0] = torch.tensor([0.1, -0.2], dtype=torch.float64)
    X, z = 0.3, 0.5
    s = [math.exp(-((X - c) ** 2) / 0.64) for c in (-1.0, 1.0)]
    want = [w + DT * GW * (si * z - SW * w) for w, si in zip((0.1, -0.2), s)]
    out_before = 0.1 * s[0] - 0.2 * s[1]
    assert net(torch.tensor([[X]], dtype=torch.float64)).item() == pytest.approx(out_before, rel=1e-14)
    net.adapt(torch.tensor([[X]], dtype=torch.float64), torch.tensor([[z]], dtype=torch.float64), DT)
    assert net.W[0, :, 0].tolist() == pytest.approx(want, rel=1e-14)
    assert net.robust(net.adapted(), torch.tensor([[X]], dtype=torch.float64), torch.tensor([[z]], dtype=torch.float64)).item() \
        == pytest.approx(z * 0.5 / 1.0)


@pytest.mark.parametrize("modification", ["sigma", "e"])
def test_adaptive_bias_one_step_by_hand(modification: str) -> None:
    """N = W (a constant per environment); W1 = W0 + dt Gamma (z - sigma W0), sigma |z| with the e-modification."""
    net = AdaptiveBias(3, 2, 2, gamma_w=GW, sigma_w=SW, modification=modification, c0=2.0, eta=1.5)
    net.W[:, 0, :] = torch.tensor([[0.1, -0.2], [0.3, 0.0]], dtype=torch.float64)
    X = torch.tensor([[5.0, -1.0, 2.0], [0.0, 0.0, 0.0]], dtype=torch.float64)
    z = torch.tensor([[0.5, -0.25], [0.1, 0.2]], dtype=torch.float64)
    assert net(X).tolist() == [[0.1, -0.2], [0.3, 0.0]]  # whatever X is
    want = []
    for w, zz in zip(([0.1, -0.2], [0.3, 0.0]), z.tolist()):
        leak = SW * (math.hypot(*zz) if modification == "e" else 1.0)
        want.append([wi + DT * GW * (zi - leak * wi) for wi, zi in zip(w, zz)])
    net.adapt(X, z, DT)
    assert net.W[:, 0, :].tolist()[0] == pytest.approx(want[0], rel=1e-14)
    assert net.W[:, 0, :].tolist()[1] == pytest.approx(want[1], rel=1e-14)
    torch.testing.assert_close(net.robust(net.adapted(), X, z), z * 2.0 / 1.5)


def test_mlp_one_step_by_hand() -> None:
    net = MLP(1, 1, 1, hidden=2, gamma_w=GW, gamma_v=GV, sigma_w=SW, sigma_v=SV, c0=2.0, eta=1.5)
    V = [[0.4, -0.7], [0.2, 0.1]]  # rows: input, bias; columns: hidden units
    W = [0.3, -0.5]
    net.V[0] = torch.tensor(V, dtype=torch.float64)
    net.W[0, :, 0] = torch.tensor(W, dtype=torch.float64)
    X, z = 0.6, -0.25
    xb = [X, 1.0]
    a = [xb[0] * V[0][j] + xb[1] * V[1][j] for j in range(2)]
    S = [_sig(v) for v in a]
    dS = [s * (1 - s) for s in S]
    out = sum(W[j] * S[j] for j in range(2))
    Xt, zt = torch.tensor([[X]], dtype=torch.float64), torch.tensor([[z]], dtype=torch.float64)
    assert net(Xt).item() == pytest.approx(out, rel=1e-14)
    # v = z (|Xb|^2 |S'W|_F^2 + |S' V^T Xb|^2 + c0) / eta
    robust = z * ((xb[0] ** 2 + xb[1] ** 2) * sum((dS[j] * W[j]) ** 2 for j in range(2))
                  + sum((dS[j] * a[j]) ** 2 for j in range(2)) + 2.0) / 1.5
    assert net.robust(net.adapted(), Xt, zt).item() == pytest.approx(robust, rel=1e-13)
    W1 = [W[j] + DT * GW * ((S[j] - dS[j] * a[j]) * z - SW * W[j]) for j in range(2)]
    V1 = [[V[i][j] + DT * GV * (xb[i] * dS[j] * W[j] * z - SV * V[i][j]) for j in range(2)] for i in range(2)]
    net.adapt(Xt, zt, DT)
    assert net.W[0, :, 0].tolist() == pytest.approx(W1, rel=1e-14)
    assert net.V[0].tolist()[0] == pytest.approx(V1[0], rel=1e-14)
    assert net.V[0].tolist()[1] == pytest.approx(V1[1], rel=1e-14)


def test_fully_tuned_rbf_one_step_by_hand() -> None:
    gc, gs, sc, ss = 0.7, 0.3, 0.02, 0.04
    net = FullyTunedRBF(1, 1, 1, centres_per_dim=2, width=0.9, gamma_w=GW, sigma_w=SW, gamma_c=gc, sigma_c=sc,
                        gamma_s=gs, sigma_s=ss, c0=0.5, eta=2.0)
    W, C, Wd = [0.2, -0.1], [-0.8, 1.1], [0.9, 1.2]
    net.W[0, :, 0] = torch.tensor(W, dtype=torch.float64)
    net.C[0, :, 0] = torch.tensor(C, dtype=torch.float64)
    net.Wd[0] = torch.tensor(Wd, dtype=torch.float64)
    X, z = 0.25, 0.4
    d2 = [(X - c) ** 2 for c in C]
    S = [math.exp(-d2[i] / Wd[i] ** 2) for i in range(2)]
    dSc = [2 * S[i] * (X - C[i]) / Wd[i] ** 2 for i in range(2)]
    dSw = [2 * S[i] * d2[i] / Wd[i] ** 3 for i in range(2)]
    lin = [dSc[i] * C[i] + dSw[i] * Wd[i] for i in range(2)]
    a = [W[i] * z for i in range(2)]
    Xt, zt = torch.tensor([[X]], dtype=torch.float64), torch.tensor([[z]], dtype=torch.float64)
    robust = z * (sum((W[i] * dSc[i]) ** 2 for i in range(2)) + sum((W[i] * dSw[i]) ** 2 for i in range(2))
                  + sum(v ** 2 for v in lin) + 0.5) / 2.0
    assert net.robust(net.adapted(), Xt, zt).item() == pytest.approx(robust, rel=1e-13)
    W1 = [W[i] + DT * GW * ((S[i] - lin[i]) * z - SW * W[i]) for i in range(2)]
    C1 = [C[i] + DT * gc * (a[i] * dSc[i] - sc * (C[i] - (-1.0, 1.0)[i])) for i in range(2)]
    Wd1 = [Wd[i] + DT * gs * (a[i] * dSw[i] - ss * (Wd[i] - 0.9)) for i in range(2)]
    net.adapt(Xt, zt, DT)
    assert net.W[0, :, 0].tolist() == pytest.approx(W1, rel=1e-14)
    assert net.C[0, :, 0].tolist() == pytest.approx(C1, rel=1e-14)
    assert net.Wd[0].tolist() == pytest.approx(Wd1, rel=1e-14)


@pytest.mark.parametrize("kind", ["rbf", "rbf_full", "mlp"])
def test_sigma_modification_decays_weights_exponentially(kind: str) -> None:
    net = get_approximator(kind)(3, 2, 2, gamma_w=GW, sigma_w=SW)
    with torch.no_grad():
        net.W.copy_(torch.randn(net.W.shape, generator=torch.Generator().manual_seed(0), dtype=torch.float64))
    w0 = net.W.clone()
    X = torch.randn(2, 3, dtype=torch.float64)
    z = torch.zeros(2, 2, dtype=torch.float64)
    n = 2000  # 4 s
    for _ in range(n):
        net.adapt(X, z, DT)
    decay = math.exp(-GW * SW * n * DT)
    ratio = net.W / w0
    # Euler at the controller rate: (1 - G s dt)^n = exp(-G s t) (1 + O(G s dt)) relative.
    assert float((ratio - decay).abs().max()) < 2 * GW * SW * DT * GW * SW * n * DT * decay + 1e-12
    assert float((ratio - decay).abs().max()) > 0.0  # and it is the discretisation, not a copy of exp


def test_e_modification_leaks_with_error_norm() -> None:
    net = RBF(2, 1, 1, modification="e", gamma_w=GW, sigma_w=SW)
    net.W.fill_(0.3)
    X = torch.zeros(1, 2, dtype=torch.float64)
    net.adapt(X, torch.zeros(1, 1, dtype=torch.float64), DT)
    assert torch.all(net.W == 0.3)  # no leakage without error
    z = torch.tensor([[0.2]], dtype=torch.float64)
    S = net.basis(X)
    w_before = net.W.clone()
    net.adapt(X, z, DT)
    want = w_before + DT * GW * (S.unsqueeze(-1) * z.unsqueeze(1) - SW * 0.2 * w_before)
    torch.testing.assert_close(net.W, want, rtol=1e-14, atol=0.0)


@pytest.mark.parametrize("kind", sorted(APPROXIMATORS))
def test_adapt_builds_no_autograd_graph(kind: str) -> None:
    """The weights are buffers tuned by the law alone: no trainable parameters (nothing for an optimizer), and as a
    run adapts them (without autograd) no graph. (Gradients of a closed-loop cost through the laws, an analysis,
    are taken by hsuav_torch.analysis.gradients: tests/test_gradients.py.)"""
    net = get_approximator(kind)(3, 3, 4)
    X = torch.randn(4, 3, dtype=torch.float64, requires_grad=True)
    z = torch.randn(4, 3, dtype=torch.float64, requires_grad=True)
    with torch.no_grad():
        net.adapt(X, z, DT)
    for name, buf in net.named_buffers():
        assert not buf.requires_grad and buf.grad_fn is None, name
    assert not any(True for _ in net.parameters())


@pytest.mark.parametrize("kind", sorted(APPROXIMATORS))
@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
@pytest.mark.parametrize("B", [1, 3, 17])
def test_batched_adaptation_equals_per_environment(kind: str, dtype: torch.dtype, B: int) -> None:
    g = torch.Generator().manual_seed(B)
    X = torch.randn(B, 3, generator=g, dtype=torch.float64).to(dtype)
    z = torch.randn(B, 3, generator=g, dtype=torch.float64).to(dtype) * 0.1
    net = get_approximator(kind)(3, 3, B, dtype=dtype)
    for _ in range(5):
        net.adapt(X, z, DT)
    out = net(X)
    tol = 1e-5 if dtype == torch.float32 else 1e-13
    for i in (0, B - 1):
        single = get_approximator(kind)(3, 3, 1, dtype=dtype)
        for _ in range(5):
            single.adapt(X[i:i + 1], z[i:i + 1], DT)
        torch.testing.assert_close(single(X[i:i + 1]), out[i:i + 1], rtol=tol, atol=tol)


def test_active_mask_freezes_environments() -> None:
    net = MLP(2, 2, 3)
    X, z = torch.randn(3, 2, dtype=torch.float64), torch.randn(3, 2, dtype=torch.float64)
    w0, v0 = net.W.clone(), net.V.clone()
    net.adapt(X, z, DT, active=torch.tensor([True, False, True]))
    assert torch.equal(net.W[1], w0[1]) and torch.equal(net.V[1], v0[1])
    assert not torch.equal(net.W[0], w0[0])


def test_normalised_adaptation_divides_by_basis_norm() -> None:
    a, b = RBF(2, 1, 1, normalize=True), RBF(2, 1, 1)
    X, z = torch.tensor([[0.1, -0.2]], dtype=torch.float64), torch.tensor([[0.3]], dtype=torch.float64)
    a.adapt(X, z, DT)
    b.adapt(X, z, DT)
    s2 = a.basis(X).pow(2).sum().item()
    torch.testing.assert_close(a.W, b.W / (1 + s2))


def test_zero_is_inert() -> None:
    net = Zero(3, 3, 2)
    X, z = torch.randn(2, 3), torch.randn(2, 3)
    assert torch.equal(net(X), torch.zeros(2, 3)) and torch.equal(net.robust(net.adapted(), X, z), torch.zeros(2, 3))
    net.adapt(X, z, DT)
    assert net.weight_norms() == {}


def test_bad_options_name_the_key() -> None:
    with pytest.raises(ConfigError, match="approximator.kind"):
        get_approximator("foo")
    with pytest.raises(ConfigError, match="approximator.modification"):
        RBF(2, 1, 1, modification="sigma2")
    with pytest.raises(ConfigError, match="approximator.gamma_w"):
        MLP(2, 1, 1, gamma_w=-1.0)
    with pytest.raises(ConfigError, match="approximator.activation"):
        MLP(2, 1, 1, activation="relu")


@pytest.mark.parametrize("kind", sorted(APPROXIMATORS))
def test_law_is_pure_and_is_what_adapt_applies(kind: str) -> None:
    """law(weights, X, z, dt) changes neither its inputs nor the buffers; adapt leaves the buffers equal to what it
    returned, with their storage kept; output, robust and functional_call evaluate N and v at the returned weights as
    the adapted net does; load_adapted writes weights into the buffers."""
    g = torch.Generator().manual_seed(3)
    X, z = torch.randn(4, 3, generator=g, dtype=torch.float64), torch.randn(4, 3, generator=g, dtype=torch.float64)
    net = get_approximator(kind)(3, 3, 4)
    for _ in range(3):  # away from the initial weights, so that every term of the law acts
        net.adapt(X, 0.1 * z, DT)
    before = {k: v.clone() for k, v in net.state_dict().items()}
    weights = net.adapted()
    new = net.law(weights, X, z, DT, torch.tensor([True, True, False, True]))
    assert all(torch.equal(v, before[k]) for k, v in net.state_dict().items())  # pure
    assert set(new) == set(net.adapted()) and all(new[k].shape == weights[k].shape for k in new)
    N_new = torch.func.functional_call(net, new, (X,))
    torch.testing.assert_close(net.output(new, X), N_new, rtol=0, atol=0)
    v_new = net.robust(new, X, z)
    storage = {k: v.data_ptr() for k, v in net.adapted().items()}
    net.adapt(X, z, DT, torch.tensor([True, True, False, True]))
    for k, v in net.adapted().items():
        assert torch.equal(v, new[k]) and v.data_ptr() == storage[k], k
        if k in net._gains():  # the weights; carried state (concurrent learning's previous signals) moves on
            assert torch.equal(v[2], before[k][2]), k  # inactive environment kept
    torch.testing.assert_close(net(X), N_new, rtol=0, atol=0)
    torch.testing.assert_close(net.robust(net.adapted(), X, z), v_new, rtol=0, atol=0)
    net.load_adapted(weights)
    assert all(torch.equal(v, weights[k]) for k, v in net.adapted().items())
