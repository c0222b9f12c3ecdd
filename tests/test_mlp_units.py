"""The MLP's hidden units learn different things: the hyperplane initialisation of V, its regressors, its validation,
and a closed-loop run in which the units' W3 trajectories spread apart (they moved as one under the former uniform
draw: docs/controller.md, "Initial hidden weights")."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

import hsuav_torch as H
from hsuav_torch.approximators import MLP
from hsuav_torch.approximators.mlp import hyperplane_init
from hsuav_torch.errors import ConfigError
from hsuav_torch.experiment.instantiate import build_approximators


def _regressor_by_hand(a: float) -> float:
    """The W-law's regressor S(a) - S'(a) a of a sigmoid unit, from its definition."""
    s = 1.0 / (1.0 + math.exp(-a))
    return s - s * (1.0 - s) * a


def test_hyperplane_init_spreads_biases_with_unit_directions() -> None:
    """Column j of V is [gain d_j; b_j] with |d_j| = 1 and b_j = bias (2 j + 1 - n_h) / n_h."""
    gain, bias, n_in, n_h = 3.0, 2.5, 3, 8
    v = hyperplane_init(n_in, n_h, gain, bias, torch.Generator().manual_seed(5))
    assert v.shape == (n_in + 1, n_h) and v.dtype == torch.float64
    torch.testing.assert_close(v[:n_in].norm(dim=0), torch.full((n_h,), gain, dtype=torch.float64))
    want = [bias * (2 * j + 1 - n_h) / n_h for j in range(n_h)]  # a_j at X = 0
    assert v[n_in].tolist() == pytest.approx(want, rel=1e-15)
    assert torch.equal(v, hyperplane_init(n_in, n_h, gain, bias, torch.Generator().manual_seed(5)))  # seeded
    assert not torch.equal(v[:n_in], hyperplane_init(n_in, n_h, gain, bias, torch.Generator().manual_seed(6))[:n_in])


def test_default_init_gives_distinct_regressors_where_uniform_gives_one_half() -> None:
    """At the trim (X = 0) and across the part of the box a manoeuvre visits (|X| <= 0.5), the default units'
    regressors S - S'a take distinct values that depend on X; the uniform +-0.5 draw's stay within 0.5 +- 0.06
    (0.02 at this seed), nearly the same for every unit and every X: the cause of the units moving alike."""
    n_in, n_h = 3, 8
    new, old = MLP(n_in, 3, 1, hidden=n_h, seed=2), MLP(n_in, 3, 1, hidden=n_h, seed=2, init="uniform")
    X = (torch.rand(200, n_in, generator=torch.Generator().manual_seed(0), dtype=torch.float64) - 0.5)
    X[0] = 0.0
    reg = {}
    for name, net in (("new", new), ("old", old)):
        V = net.V_init  # [n_in + 1, n_h]
        reg[name] = np.array([[_regressor_by_hand(float(V[:n_in, j] @ x + V[n_in, j])) for j in range(n_h)]
                              for x in X])  # [200, n_h]
        xb, a, S, dS = net._hidden(X[:1], net.V)
        assert (S - dS * a)[0].tolist() == pytest.approx(reg[name][0].tolist(), rel=1e-12)  # the module's own
    at_trim = reg["new"][0]
    assert at_trim.tolist() == pytest.approx([_regressor_by_hand(-4.0 * (n_h - 2 * j - 1) / n_h) for j in range(n_h)],
                                             rel=1e-12)  # a_j(0) = -3.5, -2.5, ..., 3.5
    assert at_trim.std() > 0.2
    # Uniform: |a| <= 0.5 (3 x 0.5 + 1) = 1.25 on this box, where S - S'a = 1/2 + a^3/24 + ... stays near 1/2.
    assert np.abs(reg["old"] - 0.5).max() <= _regressor_by_hand(1.25) - 0.5 < 0.07
    assert np.median(reg["new"].std(0)) > 0.02 > 5 * np.median(reg["old"].std(0))  # input dependence over the box


def test_init_options_are_validated_and_name_the_key() -> None:
    for kw, key in (({"init": "glorot"}, "approximator.init"), ({"init_gain": 0.0}, "approximator.init_gain"),
                    ({"init_gain": math.nan}, "approximator.init_gain"),
                    ({"init_bias": -0.1}, "approximator.init_bias")):
        with pytest.raises(ConfigError, match=key.replace(".", r"\.")):
            MLP(3, 3, 1, **kw)
    cfg = H.ExperimentConfig()
    cfg.approximator.loop3.params = {"init": "xavier"}
    loops = {k: getattr(cfg.approximator, k) for k in ("loop1", "loop2", "loop3")}
    with pytest.raises(ConfigError) as err:  # named where it was set, under params
        build_approximators(loops, 1, 0, torch.float64, torch.device("cpu"))
    assert err.value.key == "approximator.loop3.params.init"


def test_init_is_seeded_and_the_same_for_every_environment_of_a_seed() -> None:
    a, b = MLP(3, 3, 4, seed=7), MLP(3, 3, 1, seed=7)
    assert torch.equal(a.V[2], b.V[0]) and torch.equal(a.V[0], a.V[3])
    per_env = MLP(3, 3, 3, seed=[7, 8, 7])  # a grid over seeds: one draw per environment's seed
    assert torch.equal(per_env.V_init[0], b.V_init) and torch.equal(per_env.V_init[2], b.V_init)
    assert not torch.equal(per_env.V_init[1], b.V_init)
    assert torch.equal(per_env.V_init[1], MLP(3, 3, 1, seed=8).V_init)


def _w3_spread(result: H.SimResult) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per output column c of W3 (environment 0): max |W| over units and time, the units' relative spread
    D_c = RMS_{t,j}(W_jc - mean_j W_jc) / RMS_t(mean_j W_jc) (0: every unit the same trajectory), and the spread of
    their shapes, RMS_{t,j}(n_jc - mean_j n_jc) with n_jc = W_jc / RMS_t(W_jc) (0: every trajectory a multiple of one)."""
    w = result.signals["W3_env0"][:, 0].double().numpy()
    W = w.reshape(len(w), len(result.components["W3_env0"]) // 3, 3)  # [T, n_h, 3]: components w<unit>_<output>
    mean = W.mean(1, keepdims=True)
    spread = np.sqrt(((W - mean) ** 2).mean((0, 1))) / np.sqrt((mean ** 2).mean((0, 1)))
    shape = W / np.sqrt((W ** 2).mean(0, keepdims=True))
    return np.abs(W).max((0, 1)), spread, np.sqrt(((shape - shape.mean(1, keepdims=True)) ** 2).mean((0, 1)))


def test_hidden_units_w3_trajectories_differ_in_closed_loop() -> None:
    """5 s of the manoeuvre (the alpha step at 2 s, the bank reversal at 4 s), nominal vehicle, default MLP: in every
    output of W3 the 8 units' trajectories spread apart by more than 20 % of their mean trajectory (measured: 43-45 %;
    the former uniform init: 0.4-0.5 %), and in pitch, where the inputs (alpha, delta_e) move, their shapes differ
    (measured: 0.029; the uniform init: 0.001)."""
    cfg = H.ExperimentConfig()
    cfg.sim.duration, cfg.sim.log_dt = 5.0, 0.02
    result = H.simulate(cfg)
    assert float(result.metrics["diverged"].sum()) == 0.0
    moved, spread, shape = _w3_spread(result)
    assert (moved > 1e-5).all(), moved  # every output adapts in this manoeuvre
    assert (spread > 0.2).all(), spread
    assert shape[1] > 0.01, shape


def test_tensorboard_weight_charts_say_what_each_line_is() -> None:
    """The Custom Scalars charts group W by output (named) with one line per hidden unit (MLP: V is logged), basis
    function (RBF) or the bias, and V by hidden unit with one line per input."""
    from hsuav_torch.experiment.tensorboard import _layout

    def comps(prefix: str, rows: int, cols: int) -> tuple[torch.Tensor, tuple[str, ...]]:
        return torch.zeros(1, rows * cols), tuple(f"{prefix}{r}_{c}" for r in range(rows) for c in range(cols))

    charts = {"mlp": _layout({"W3_env0": comps("w", 8, 3), "V3_env0": comps("v", 4, 8)})["adapted weights"],
              "rbf": _layout({"W3_env0": comps("w", 27, 3)})["adapted weights"],
              "bias": _layout({"W3_env0": comps("w", 1, 3)})["adapted weights"],
              "deep": _layout({"W3_env0": comps("w", 9, 3), "V13_env0": comps("v1", 4, 8),
                               "V23_env0": comps("v2", 9, 8), "Hs3_env0": comps("hs", 10, 27)})["adapted weights"],
              "min_learning": _layout({"theta3_env0": comps("theta", 1, 1)})["adapted weights"]}
    assert list(charts["mlp"])[:4] == [
        "W3 output 0 (p): one line per hidden unit, w<unit>_0 (environment 0)",
        "W3 output 1 (q): one line per hidden unit, w<unit>_1 (environment 0)",
        "W3 output 2 (r): one line per hidden unit, w<unit>_2 (environment 0)",
        "V3 hidden unit 0: one line per input, v<input>_0, the last the bias (environment 0)"]
    assert charts["mlp"]["W3 output 1 (q): one line per hidden unit, w<unit>_1 (environment 0)"] == [
        "Multiline", [r"weights/W3/[a-z]+\d+_1$"]]
    assert list(charts["rbf"])[0] == "W3 output 0 (p): one line per basis function, w<function>_0 (environment 0)"
    assert list(charts["bias"])[2] == "W3 output 2 (r): the adaptive bias, w0_2 (environment 0)"
    # the deep network's inner layers are charted, a carried state that is not a weight (a history stack) is not
    assert list(charts["deep"])[0] == "W3 output 0 (p): one line per hidden unit, w<unit>_0 (environment 0)"
    assert "V13 unit 0 of hidden layer 1: one line per input of the layer, the last the bias (environment 0)" in \
        charts["deep"]
    assert len(charts["deep"]) == 3 + 8 + 8 and not any(c.startswith("Hs") for c in charts["deep"])
    assert list(charts["min_learning"]) == ["theta3: the estimate of |W*|^2 (environment 0)"]
