"""Gradients of the closed-loop cost with respect to the gains (hsuav_torch.analysis.gradients).

Checked against central finite differences of the same cost (float64, 0.2 s), and the differentiable rollout against
a plain :func:`simulate` of the same config: computing a gradient changes nothing the loop simulates, the weights
adapting included.
"""

from __future__ import annotations

import pytest
import torch

import hsuav_torch as H
from hsuav_torch.analysis.gradients import GradientResult, closed_loop_gradient, evaluate_gains, per_env_cost
from hsuav_torch.experiment.config import ObjectiveConfig
from hsuav_torch.errors import ConfigError

# Every environment the same uncertain vehicle (explicit multipliers), so that the finite differences fly in one
# batch, one perturbed gain per environment. The steps come early so that 0.2 s holds an alpha step and a bank step.
MULT = {"aero": 1.15, "mass": 0.93, "inertia": 1.07}
SCENARIO = {"name": "manoeuvre", "params": {"alpha_steps_deg": [[0.02, 0.25]], "mu_steps_deg": [[0.06, 15.0]]}}
GAINS = {"controller.k2": 11.0, "controller.k3": 13.0, "controller.tau3": 0.02, "controller.prefilter_omega": 2.0,
         "approximator.loop3.gamma_w": 10.0}
HORIZON = 0.15


def same_vehicles(B: int) -> dict:
    return {"sim": {"batch_size": B}, "uncertainty": {"overrides": {str(i): MULT for i in range(B)}},
            "scenario": SCENARIO}


@pytest.fixture(scope="module")
def reference() -> GradientResult:
    return closed_loop_gradient(same_vehicles(1), GAINS, horizon_s=HORIZON)


def test_gradient_matches_central_differences(reference) -> None:
    """Central differences with a relative step of 1e-4: truncation error O(h^2 J''') and round-off O(1e-16 J / h)
    are both below 1e-7 of these gradients (steps of 1e-3 and 1e-5 agree with autograd to 3e-7), so 1e-5 relative
    is a tolerance with two orders of margin that a wrong derivative (a missed path: ~1e-2 or more) cannot pass."""
    keys, eps = list(GAINS), 1e-4
    per_env = {k: torch.tensor([GAINS[k] * (1 + s * eps * (i == j)) for i in range(len(keys)) for s in (1, -1)],
                               dtype=torch.float64) for j, k in enumerate(keys)}
    c = closed_loop_gradient(same_vehicles(2 * len(keys)), per_env, horizon_s=HORIZON, grad=False).per_env
    assert torch.allclose(c, c[:1].expand_as(c), rtol=1e-3)  # the same vehicle everywhere
    for j, k in enumerate(keys):
        fd = float(c[2 * j] - c[2 * j + 1]) / (2 * eps * GAINS[k])
        g = float(reference.grad[k])
        assert g != 0.0
        assert abs(fd - g) <= 1e-5 * abs(g), (k, g, fd)


def test_cost_is_the_metrics_cost(reference) -> None:
    """The differentiable cost, summed from the periods' outputs, equals the cost of the run's own StreamingMetrics."""
    assert reference.cost == pytest.approx(float(per_env_cost(reference.metrics, ObjectiveConfig()).mean()), rel=1e-12)
    assert reference.cost == pytest.approx(float(reference.per_env.mean()), rel=1e-15)


def test_rollout_is_the_simulation() -> None:
    """The rollout with autograd on flies the trajectory of a plain simulate() (inference mode), the adapted weights
    included, to 1e-10, and its cost is the cost of the plain run's metrics."""
    horizon = 0.12
    cfg = {"sim": {"batch_size": 2, "duration": horizon, "log_dt": 0.01},
           "uncertainty": {"ranges": {"aero": 0.2, "mass": 0.1, "inertia": 0.1}}, "scenario": SCENARIO}
    ev = evaluate_gains(cfg, {"controller.k2": 11.0}, horizon_s=horizon, log_dt=0.01)  # a plain simulate() run
    plain = ev["result"]
    seen: dict[str, list] = {"x": [], "W3": [], "V2": []}

    def on_period(k, out, carry) -> None:
        if k % 5 == 0:
            weights = carry.controller.weights
            seen["x"].append(torch.stack(tuple(out["x"]), -1).detach().clone())
            seen["W3"].append(weights["loop3"]["W"][:1].detach().flatten(1).clone())
            seen["V2"].append(weights["loop2"]["V"][:1].detach().flatten(1).clone())

    r = closed_loop_gradient(cfg, {"controller.k2": 11.0, "approximator.loop3.gamma_w": 10.0}, horizon_s=horizon,
                             on_period=on_period)
    assert bool(torch.isfinite(torch.stack(list(r.grad.values()))).all())
    x, W3, V2 = (torch.stack(seen[k]) for k in ("x", "W3", "V2"))
    assert x.shape == plain.signals["x"].shape
    assert torch.allclose(x, plain.signals["x"], rtol=0, atol=1e-10 * float(x.abs().max()))
    assert float(W3.abs().max()) > 1e-6  # the weights did adapt
    assert torch.allclose(W3, plain.signals["W3_env0"], rtol=0, atol=1e-10)
    assert torch.allclose(V2, plain.signals["V2_env0"], rtol=0, atol=1e-10)
    assert r.cost == pytest.approx(ev["cost"], rel=1e-10)


def test_truncated_backpropagation() -> None:
    """Windows of 10 periods: the cost is exact and per-environment gains give per-environment gradients. The
    truncated gradient is biased (it leaves out the parameters' effect through the state at each window's start:
    docs/gradients.md measures the bias against the window length), so only its sign is checked here."""
    cfg = same_vehicles(2)
    gains = {"controller.k2": torch.tensor([11.0, 11.0], dtype=torch.float64)}
    full = closed_loop_gradient(cfg, gains, horizon_s=0.06)
    cut = closed_loop_gradient(cfg, gains, horizon_s=0.06, window=10)
    assert cut.window == 10 and full.window is None
    assert cut.cost == pytest.approx(full.cost, rel=1e-12)
    g, gc = full.grad["controller.k2"], cut.grad["controller.k2"]
    assert g.shape == (2,) and torch.allclose(g[0], g[1], rtol=1e-9)  # the same vehicle: the same sensitivity
    assert bool(torch.isfinite(gc).all()) and bool((torch.sign(gc) == torch.sign(g)).all()) and float(g[0]) != 0.0


def test_divergence_penalty_and_bad_keys() -> None:
    m = {"alpha_rms_deg": torch.tensor([0.01, 0.02]), "rate_rms_deg_s": torch.tensor([5.0, 5.0]),
         "effort_rms_deg": torch.tensor([1.0, 1.0]), "diverged": torch.tensor([0.0, 1.0])}
    c = per_env_cost(m, ObjectiveConfig(channels=["alpha"], rate_weight=1e-3, effort_weight=0.5, divergence_value=7.0))
    assert torch.allclose(c, torch.tensor([0.515, 7.0], dtype=torch.float64))
    with pytest.raises(ConfigError, match="controller.k9"):
        closed_loop_gradient(same_vehicles(1), {"controller.k9": 1.0}, horizon_s=0.01)
    with pytest.raises(ConfigError, match="controller.k2"):
        closed_loop_gradient(same_vehicles(1), {"controller.k2": -1.0}, horizon_s=0.01)
    with pytest.raises(ConfigError, match=r"approximator.loop3.gamma_v.*RBF"):  # an RBF has no gamma_v
        closed_loop_gradient({**same_vehicles(1), "approximator": {"loop3": {"kind": "rbf"}}},
                             {"approximator.loop3.gamma_v": 1.0}, horizon_s=0.01)


def test_tables_cached_during_an_inference_mode_run_serve_autograd() -> None:
    """The plant's cached tables (fit coefficients, atmosphere segments) made while a run computes in
    ``torch.inference_mode`` are ordinary tensors: a gradient through the plant in the same process works."""
    from hsuav_torch import _lowering

    plant = H.WingedCone()
    tr = H.trim(plant)
    _lowering._TABLE_CACHE.clear()
    for polys in _lowering._POLYNOMIALS.values():
        polys._cache.clear()
    with torch.inference_mode():
        plant.derivatives(tr.x, tr.u)  # fills the caches
    x = tr.x.clone().requires_grad_(True)
    plant.derivatives(x, tr.u)[:, 9:12].sum().backward()
    assert torch.isfinite(x.grad).all() and x.grad.abs().sum() > 0


def test_tuner_refuses_bad_keys_and_bounds_before_simulating() -> None:
    from hsuav_torch.analysis.gradients import tune_gains

    with pytest.raises(ConfigError, match="controller.k9"):
        tune_gains({"sim": {"batch_size": 1}}, ["controller.k9"], steps=1)
    with pytest.raises(ConfigError, match="bounds.controller.k2"):
        tune_gains({"sim": {"batch_size": 1}}, ["controller.k2"], steps=1, bounds={"controller.k2": (0.0, 5.0)})
