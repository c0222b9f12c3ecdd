"""The catalog's approximators (min_learning, chebyshev, fuzzy, deep, concurrent): each law against a one-step update
computed by hand from its source's equation, each selected by the config, each adapting in the closed loop, each
refusing a bad parameter by its key; concurrent learning's carried state through the compiled period."""

from __future__ import annotations

import math

import pytest
import torch
from hydra import compose, initialize_config_dir

import hsuav_torch as H
from hsuav_torch.approximators import APPROXIMATORS, Chebyshev, ConcurrentRBF, Deep, Fuzzy, MinLearning
from hsuav_torch.errors import ConfigError
from hsuav_torch.experiment.app import CONF_DIR
from hsuav_torch.experiment.plan import resolve
from hsuav_torch.experiment.simulation import as_experiment_config, build

DT, F64 = 0.002, torch.float64
CATALOG = {"min_learning": MinLearning, "chebyshev": Chebyshev, "fuzzy": Fuzzy, "deep": Deep,
           "concurrent": ConcurrentRBF}


def _t(*rows: float | list[float]) -> torch.Tensor:
    return torch.tensor([list(rows)] if not isinstance(rows[0], list) else list(rows), dtype=F64)


def _built(cfg) -> dict:
    """The approximators, by loop, that the composed config ``cfg`` builds."""
    return build(resolve(as_experiment_config(cfg)))[2].approx


def _composed(*overrides: str):
    with initialize_config_dir(config_dir=CONF_DIR, version_base=None):
        return compose("config", overrides=list(overrides))


# --- each law by hand -----------------------------------------------------------------------------------------------
def test_min_learning_one_step_by_hand() -> None:
    """theta_dot = gamma (|z|^2 S^T S / (2 a^2) - sigma theta), v = z (theta S^T S / (2 a^2) + c0 / eta), N = 0:
    one input, centres -1 and 1 (2 per dimension), width 1, two channels sharing theta."""
    net = MinLearning(1, 2, 1, centres_per_dim=2, width=1.0, a=0.5, gamma_w=10.0, sigma_w=0.01, c0=0.5, eta=2.0)
    net.theta.fill_(0.5)
    x, z = 0.3, (0.2, -0.1)
    sts = math.exp(-2 * (x + 1) ** 2) + math.exp(-2 * (x - 1) ** 2)  # S^T S, S_i = exp(-(x - c_i)^2)
    z2 = z[0] ** 2 + z[1] ** 2
    theta = 0.5 + DT * 10.0 * (z2 * sts / (2 * 0.25) - 0.01 * 0.5)
    v_gain = 0.5 * sts / (2 * 0.25) + 0.5 / 2.0
    X, Z = _t(x), _t(*z)
    torch.testing.assert_close(net.robust(net.adapted(), X, Z), _t(z[0] * v_gain, z[1] * v_gain), rtol=1e-14, atol=0)
    assert torch.equal(net(X), torch.zeros(1, 2, dtype=F64))
    net.adapt(X, Z, DT)
    assert net.theta.item() == pytest.approx(theta, rel=1e-14)


def test_chebyshev_one_step_by_hand() -> None:
    """W_dot = gamma (S z - sigma W) with S the products T_m1(x1) T_m2(x2), m1 + m2 <= 2, inputs clipped to [-1, 1]:
    T0 = 1, T1 = x, T2 = 2 x^2 - 1; multi-indices in the order (0,0) (0,1) (0,2) (1,0) (1,1) (2,0)."""
    net = Chebyshev(2, 1, 1, degree=2, gamma_w=5.0, sigma_w=0.1)
    w0 = [0.1, -0.2, 0.3, 0.0, 0.5, -0.4]
    net.W.copy_(torch.tensor(w0, dtype=F64).reshape(1, 6, 1))
    for x1, x2 in ((0.5, -0.3), (1.7, -0.3)):  # the second clipped: x1 -> 1
        c1 = min(x1, 1.0)
        S = [1.0, x2, 2 * x2**2 - 1, c1, c1 * x2, 2 * c1**2 - 1]
        torch.testing.assert_close(net.basis(_t(x1, x2)), _t(*S), rtol=1e-15, atol=0)
    S, z = [1.0, -0.3, -0.82, 0.5, -0.15, -0.5], 0.2
    net.adapt(_t(0.5, -0.3), _t(z), DT)
    expected = [w + DT * 5.0 * (s * z - 0.1 * w) for w, s in zip(w0, S)]
    torch.testing.assert_close(net.W.flatten(), torch.tensor(expected, dtype=F64), rtol=1e-14, atol=1e-16)
    assert Chebyshev(3, 3, 1).W.shape == (1, 20, 3) and Chebyshev(4, 2, 1).W.shape == (1, 35, 2)  # C(n + 3, n)


def test_fuzzy_one_step_by_hand() -> None:
    """Gaussian sets at -1, 0, 1 (width 1), xi_l = mu_l / sum mu, W_dot = gamma (xi z - sigma W); far from every
    centre the basis is still a partition of unity."""
    net = Fuzzy(1, 1, 1, centres_per_dim=3, width=1.0, gamma_w=20.0, sigma_w=0.05)
    w0 = [0.3, -0.1, 0.2]
    net.W.copy_(torch.tensor(w0, dtype=F64).reshape(1, 3, 1))
    x, z = 0.4, -0.3
    mu = [math.exp(-((x - c) ** 2)) for c in (-1.0, 0.0, 1.0)]
    xi = [m / sum(mu) for m in mu]
    torch.testing.assert_close(net(_t(x)), _t(sum(w * s for w, s in zip(w0, xi))), rtol=1e-14, atol=0)
    net.adapt(_t(x), _t(z), DT)
    expected = [w + DT * 20.0 * (s * z - 0.05 * w) for w, s in zip(w0, xi)]
    torch.testing.assert_close(net.W.flatten(), torch.tensor(expected, dtype=F64), rtol=1e-14, atol=1e-16)
    far = net.basis(_t(60.0))
    assert torch.isfinite(far).all() and far.sum().item() == pytest.approx(1.0) and far[0, 2].item() == 1.0


def test_deep_one_step_by_hand() -> None:
    """One input, one unit per hidden layer, one output: N = w1 h2 + w2, h2 = tanh(v2 h1 + b2), h1 = tanh(v1 x + b1).
    Each weight moves by gamma (dN/dtheta z - sigma theta), the derivatives by the chain rule written out here."""
    net = Deep(1, 1, 1, hidden=1, gamma_w=3.0, gamma_v=2.0, sigma_w=0.01, sigma_v=0.02)
    v1, b1, v2, b2, w1, w2 = 0.7, -0.2, 1.3, 0.1, 0.4, -0.3
    net.V1.copy_(torch.tensor([[[v1], [b1]]], dtype=F64))
    net.V2.copy_(torch.tensor([[[v2], [b2]]], dtype=F64))
    net.W.copy_(torch.tensor([[[w1], [w2]]], dtype=F64))
    x, z = 0.5, 0.25
    h1 = math.tanh(v1 * x + b1)
    h2 = math.tanh(v2 * h1 + b2)
    assert net(_t(x)).item() == pytest.approx(w1 * h2 + w2, rel=1e-14)
    g2 = w1 * (1 - h2**2)  # dN/da2
    g1 = g2 * v2 * (1 - h1**2)  # dN/da1
    expected = {"W": [w1 + DT * 3.0 * (h2 * z - 0.01 * w1), w2 + DT * 3.0 * (z - 0.01 * w2)],
                "V2": [v2 + DT * 2.0 * (g2 * h1 * z - 0.02 * v2), b2 + DT * 2.0 * (g2 * z - 0.02 * b2)],
                "V1": [v1 + DT * 2.0 * (g1 * x * z - 0.02 * v1), b1 + DT * 2.0 * (g1 * z - 0.02 * b1)]}
    net.adapt(_t(x), _t(z), DT)
    for name, values in expected.items():
        torch.testing.assert_close(getattr(net, name).flatten(), torch.tensor(values, dtype=F64), rtol=1e-14,
                                   atol=1e-16, msg=name)


def test_deep_inner_laws_are_the_jacobian_transposed_times_z() -> None:
    """Without leakage, each layer's step (at gamma = 1 and dt = 1 s) is (dN/dV_j)^T z: checked against autograd's
    gradient of z^T N at 3 units per layer, 2 inputs, 2 outputs, 3 environments."""
    g = torch.Generator().manual_seed(5)
    X, z = torch.randn(3, 2, generator=g, dtype=F64), torch.randn(3, 2, generator=g, dtype=F64)
    net = Deep(2, 2, 3, hidden=3, gamma_w=1.0, gamma_v=1.0, sigma_w=0.0, sigma_v=0.0)
    net.W.copy_(torch.randn(net.W.shape, generator=g, dtype=F64))
    weights = {k: v.clone().requires_grad_(True) for k, v in net.adapted().items()}
    (net.output(weights, X) * z).sum().backward()
    with torch.no_grad():
        new = net.law({k: v.detach() for k, v in weights.items()}, X, z, 1.0)
    for name, w in weights.items():
        torch.testing.assert_close(new[name] - w.detach(), w.grad, rtol=1e-12, atol=1e-14, msg=name)


def test_concurrent_learning_three_steps_by_hand() -> None:
    """W_dot = gamma (S z - sigma W - sum_j S_j (W^T S_j - Delta_j)), the pairs (S(X(k-1)), Delta_hat(k-1)) with
    Delta_hat(k-1) = (z(k) - z(k-1))/dt + k_e z(k-1) + N(k-1) + v(k-1): one input, centres -1 and 1, a stack of 2.
    Period 0 records nothing (no previous period), periods 1 and 2 record one pair each."""
    gam, sig, ke, c0, eta = 10.0, 0.01, 2.0, 0.5, 1.0
    net = ConcurrentRBF(1, 1, 1, centres_per_dim=2, width=1.0, gamma_w=gam, sigma_w=sig, c0=c0, eta=eta,
                        stack_size=2, error_gain=ke, novelty=0.1)
    S = lambda x: [math.exp(-((x + 1) ** 2)), math.exp(-((x - 1) ** 2))]  # noqa: E731
    xs, zs = (0.2, -0.6, 0.9), (0.05, 0.02, -0.03)
    W, stack, prev = [0.0, 0.0], [], None
    for x, z in zip(xs, zs):
        s = S(x)
        u = sum(w * si for w, si in zip(W, s)) + z * c0 / eta  # N + v at this period's weights
        if prev is not None:
            s_p, z_p, u_p = prev
            stack.append((s_p, (z - z_p) / DT + ke * z_p + u_p))
        hist = [sum(sj[i] * (sum(w * q for w, q in zip(W, sj)) - dj) for sj, dj in stack) for i in range(2)]
        W = [w + DT * gam * (si * z - sig * w - h) for w, si, h in zip(W, s, hist)]
        prev = (s, z, u)
        net.adapt(_t(x), _t(z), DT)
        torch.testing.assert_close(net.W.flatten(), torch.tensor(W, dtype=F64), rtol=1e-12, atol=1e-15)
    assert net.Hn.item() == 2
    torch.testing.assert_close(net.Hs[0], torch.tensor([sj for sj, _ in stack], dtype=F64), rtol=1e-14, atol=0)
    torch.testing.assert_close(net.Hd[0, :, 0], torch.tensor([dj for _, dj in stack], dtype=F64), rtol=1e-12, atol=0)
    # Period 3 records period 2's pair (S(0.9) is new against S(-0.6)) into the oldest slot, 0; period 4's pair
    # has period 3's regressor, S(0.9) again, the last recorded one: not new, not recorded.
    net.adapt(_t(0.9), _t(0.0), DT)
    assert net.Hn.item() == 3
    torch.testing.assert_close(net.Hs[0, 0], torch.tensor(S(0.9), dtype=F64), rtol=1e-14, atol=0)
    net.adapt(_t(0.9), _t(0.0), DT)
    assert net.Hn.item() == 3


def test_concurrent_state_is_carried_logged_and_in_the_state_dict() -> None:
    """The stack and the previous period's signals are adapted state beyond the weights: ``adapted()`` lists them
    after W, ``_gains()`` names W alone (the weight norms and the Lyapunov value are the RBF's), they are buffers
    (state_dict) and load_adapted writes them back; a stack entry wraps around after stack_size recordings."""
    net = ConcurrentRBF(3, 3, 2, stack_size=3, novelty=0.0)
    assert list(net.adapted()) == ["W", "Hs", "Hd", "Hn", "S_prev", "z_prev", "u_prev", "started"]
    assert list(net._gains()) == ["W"] and set(net.weight_norms()) == {"W"}
    assert {"Hs", "Hd", "Hn", "S_prev", "z_prev", "u_prev", "started"} <= set(net.state_dict())
    g = torch.Generator().manual_seed(1)
    for _ in range(6):
        net.adapt(torch.randn(2, 3, generator=g, dtype=F64), 0.1 * torch.randn(2, 3, generator=g, dtype=F64), DT)
    assert net.Hn.flatten().tolist() == [5.0, 5.0]  # every period after the first recorded (novelty 0)
    snap = {k: v.clone() for k, v in net.adapted().items()}
    fresh = ConcurrentRBF(3, 3, 2, stack_size=3, novelty=0.0)
    fresh.load_state_dict(net.state_dict())
    assert all(torch.equal(fresh.adapted()[k], v) for k, v in snap.items())
    assert ConcurrentRBF.state_elements(3, 3, stack_size=3) == sum(v[0].numel() for v in snap.values())


@pytest.mark.parametrize("kind", sorted(CATALOG))
def test_state_elements_count_the_adapted_state(kind: str) -> None:
    net = CATALOG[kind](3, 3, 2)
    assert CATALOG[kind].state_elements(3, 3) == sum(v[0].numel() for v in net.adapted().values())


@pytest.mark.parametrize("kind", sorted(CATALOG))
def test_law_keeps_the_carried_layout_at_large_batches(kind: str) -> None:
    """From SMALL_BATCH environments on, the controller passes X and z stored batch-innermost; every tensor the law
    returns keeps the strides of the buffer it replaces (size-1 dimensions aside), so that a compiled period's carry
    fits the graph from one period to the next."""
    from hsuav_torch._lowering import SMALL_BATCH, stack_columns

    g = torch.Generator().manual_seed(0)
    X = stack_columns([2 * torch.rand(SMALL_BATCH, generator=g, dtype=F64) - 1 for _ in range(3)])
    z = stack_columns([1e-3 * torch.rand(SMALL_BATCH, generator=g, dtype=F64) for _ in range(3)])
    assert X.stride() == (1, SMALL_BATCH)
    net = CATALOG[kind](3, 3, SMALL_BATCH)
    weights = net.adapted()
    for name, new in net.law(net.law(weights, X, z, DT), X, z, DT).items():
        strides = lambda t: [s for s, n in zip(t.stride(), t.shape) if n > 1]  # noqa: E731
        assert strides(new) == strides(weights[name]), name


# --- selection, refusal ---------------------------------------------------------------------------------------------
@pytest.mark.parametrize("kind", sorted(CATALOG))
def test_selected_by_name_and_by_target(kind: str) -> None:
    """``approximator=<name>`` puts the class in every step; ``approximator.loop3._target_=<module>.<Class>`` in step
    3 alone (the registry and the dotted path name the same class)."""
    cls = CATALOG[kind]
    assert APPROXIMATORS[kind] is cls
    assert all(type(a) is cls for a in _built(_composed(f"approximator={kind}", "sim.batch_size=2")).values())
    target = f"approximator.loop3._target_={cls.__module__}.{cls.__qualname__}"
    approx = _built(_composed(target, "sim.batch_size=2"))
    assert type(approx["loop3"]) is cls and type(approx["loop2"]) is not cls


@pytest.mark.parametrize("kind, override, key", [
    ("min_learning", "+approximator.loop3.params.a=-1", "approximator.loop3.params.a"),
    ("chebyshev", "+approximator.loop2.params.degree=1.5", "approximator.loop2.params.degree"),
    ("fuzzy", "approximator.loop3.width=0", "approximator.loop3.width"),
    ("deep", "+approximator.loop3.params.init_bias=-2", "approximator.loop3.params.init_bias"),
    ("concurrent", "+approximator.loop3.params.stack_size=0", "approximator.loop3.params.stack_size"),
])
def test_a_bad_parameter_is_refused_by_its_key(kind: str, override: str, key: str) -> None:
    with pytest.raises(ConfigError) as err:
        _built(_composed(f"approximator={kind}", "sim.batch_size=2", override))
    assert err.value.key == key


# --- closed loop ----------------------------------------------------------------------------------------------------
# adapting / frozen mean RMS alpha error must stay below this (8 vehicles of uncertainty=moderate, 1.5 s of the
# manoeuvre). Measured: min_learning 0.064, chebyshev 0.296, fuzzy 0.556, deep 0.261, concurrent 0.251 (frozen:
# 0.0201 deg, the robust terms alone).
RATIO = {"min_learning": 0.3, "chebyshev": 0.5, "fuzzy": 0.7, "deep": 0.5, "concurrent": 0.5}


@pytest.mark.slow
@pytest.mark.parametrize("kind", sorted(CATALOG))
def test_adaptation_is_what_reduces_the_error(kind: str) -> None:
    """Each architecture, selected by its config, against itself with every step's adaptive law off (weights at
    their initial values, robust terms on): adapting must cut the mean RMS alpha error to RATIO of the frozen one.
    Fails with the law disabled (then the two runs are the same run)."""
    common = [f"approximator={kind}", "sim.duration=1.5", "sim.batch_size=8", "sim.compile=false", "sim.log_dt=0",
              "logger=none", "sim.approximation_metrics=false", "uncertainty=moderate"]
    adapting = H.simulate(_composed(*common)).metrics
    frozen = H.simulate(_composed(*common, *(f"approximator.loop{i}.adapt=false" for i in (1, 2, 3)))).metrics
    assert int(adapting["diverged"].sum()) == 0
    assert adapting["alpha_rms_deg"].mean() < RATIO[kind] * frozen["alpha_rms_deg"].mean()


@pytest.mark.slow
def test_concurrent_state_goes_through_the_compiled_period() -> None:
    """A compiled run of the concurrent learning approximator (sim.compile=true) flies the eager trajectory, and its
    logged history stack (environment 0's Hs3, Hd3) is the eager one: the carried state goes through the compiled
    period's carry like the weights. One compile (~1 min)."""
    common = ["approximator=concurrent", "sim.duration=0.2", "sim.batch_size=2", "sim.log_dt=0.02", "logger=none",
              "uncertainty=moderate"]
    eager = H.simulate(_composed(*common, "sim.compile=false"))
    fast = H.simulate(_composed(*common, "sim.compile=true"))
    assert fast.info["compile"]["how"] in ("compiled", "loaded", "reused")
    torch.testing.assert_close(fast.signal("x"), eager.signal("x"), rtol=1e-10, atol=1e-12)
    for name in ("W3_env0", "Hs3_env0", "Hd3_env0", "Hn3_env0"):
        torch.testing.assert_close(fast.signals[name], eager.signals[name], rtol=1e-10, atol=1e-12, msg=name)
    assert eager.signals["Hn3_env0"][-1].item() > 0 and eager.signals["Hs3_env0"][-1].abs().max() > 0
