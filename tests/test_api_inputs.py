"""Argument checks of the public API: each bad input raises an error naming the argument and what was expected,
valid inputs still work, and the closed loop's calls (states as columns) run no check at all."""

from __future__ import annotations

import math
import pickle

import numpy as np
import pytest
import torch

import hsuav_torch as H
from hsuav_torch import _checks
from hsuav_torch.errors import ArgumentError

NAN, INF = float("nan"), float("inf")
B = 2


@pytest.fixture
def xu(trim_default) -> tuple[torch.Tensor, torch.Tensor]:
    """A valid state [2, 12] and input [2, 4] (float64, CPU): the default trim, twice."""
    return trim_default.x.repeat(B, 1), trim_default.u.repeat(B, 1)


def _poke(t: torch.Tensor, env: int, col: int, v: float) -> torch.Tensor:
    t = t.clone()
    t[env, col] = v
    return t


# (x, u) -> (bad x, bad u); the argument the message must name; a fragment of what it says is expected or got.
BAD_SIGNALS = {
    "x_11_columns": (lambda x, u: (x[:, :11], u), "x", r"\[B, 12\]"),
    "u_5_columns": (lambda x, u: (x, torch.cat((u, u[:, :1]), -1)), "u", r"\[B, 4\] \(delta_e, delta_a, delta_r"),
    "u_3_columns": (lambda x, u: (x, u[:, :3]), "u", r"\[B, 4\]"),
    "x_1d": (lambda x, u: (x[0], u), "x", r"shape \(12,\)"),
    "x_3d": (lambda x, u: (x.unsqueeze(0), u), "x", r"\[B, 12\]"),
    "x_float32": (lambda x, u: (x.float(), u), "x", "of torch.float64"),
    "u_int64": (lambda x, u: (x, u.long()), "u", "of torch.float64"),
    "x_numpy": (lambda x, u: (x.numpy(), u), "x", r"ndarray of shape \(2, 12\)"),
    "u_list": (lambda x, u: (x, u.tolist()), "u", r"\blist\b"),
    "u_batch_3": (lambda x, u: (x, u[:1].repeat(3, 1)), "u", r"batch sizes x: 2, u: 3"),
    "x_nan": (lambda x, u: (_poke(x, 1, 3, NAN), u), "x", r"NaN in environment 1 \(V\)"),
    "x_inf": (lambda x, u: (_poke(x, 0, 6, -INF), u), "x", r"-inf in environment 0 \(alpha\)"),
    "u_nan": (lambda x, u: (x, _poke(u, 1, 3, NAN)), "u", r"NaN in environment 1 \(throttle\)"),
}

# The public WingedCone methods taking a state and an input, called with tensors.
METHODS = {
    "step": lambda p, x, u: p.step(x, u, 0.002),
    "derivatives": lambda p, x, u: p.derivatives(x, u),
    "forces_moments": lambda p, x, u: p.forces_moments(x, u),
    "coefficients": lambda p, x, u: p.coefficients(x, u, torch.full((B,), 15.0, dtype=torch.float64)),
    "control_effectiveness": lambda p, x, u: p.control_effectiveness(x, u),
    "control_effectiveness_rows": lambda p, x, u: p.control_effectiveness_rows(x, u),
    "outside_fit_range": lambda p, x, u: p.outside_fit_range(x, u),
}


@pytest.mark.parametrize("method", list(METHODS))
@pytest.mark.parametrize("case", list(BAD_SIGNALS))
def test_bad_state_or_input_names_the_argument(xu, method: str, case: str) -> None:
    make, name, fragment = BAD_SIGNALS[case]
    x, u = make(*xu)
    with pytest.raises(ArgumentError, match=rf"invalid argument [^:]*\b{name}\b.*{fragment}") as err:
        METHODS[method](H.WingedCone(batch_size=B), x, u)
    assert name in err.value.name


def test_batch_sizes_must_broadcast_with_the_plant(xu) -> None:
    x, u = xu
    one = H.WingedCone()
    assert one.forces_moments(x, u[:1])["L"].shape == (B,)  # one environment at several states: broadcast
    with pytest.raises(ArgumentError, match=r"invalid argument x, u: got batch sizes x: 2, u: 3; "
                                            r"expected batch sizes that are 1 or one common size"):
        one.forces_moments(x, u[:1].repeat(3, 1))
    with pytest.raises(ArgumentError, match=r"invalid argument x: got batch sizes x: 2, u: 1; "
                                            r"expected batch sizes 1 or B = 1"):
        one.step(x, u[:1], 0.002)  # step counts fit-range exits per environment of the plant


@pytest.mark.parametrize("x_only", ["x_11_columns", "x_float32", "x_nan"])
def test_derivatives_from_forces_checks_x(xu, x_only: str) -> None:
    plant = H.WingedCone(batch_size=B)
    fm = plant.forces_moments(*xu)
    x, _ = BAD_SIGNALS[x_only][0](*xu)
    with pytest.raises(ArgumentError, match="invalid argument x"):
        plant.derivatives_from_forces(x, fm)


@pytest.mark.parametrize("alpha, mach, name", [
    (torch.zeros(B, 1, dtype=torch.float64), torch.full((B,), 15.0, dtype=torch.float64), "alpha"),
    (torch.zeros(B, dtype=torch.float64), torch.full((B,), NAN, dtype=torch.float64), "mach"),
    (torch.zeros(B, dtype=torch.float32), torch.full((B,), 15.0, dtype=torch.float64), "alpha"),
])
def test_lift_coefficient_checks_alpha_and_mach(xu, alpha, mach, name: str) -> None:
    with pytest.raises(ArgumentError, match=f"invalid argument {name}: .*expected (a tensor \\[B\\]|finite)"):
        H.WingedCone(batch_size=B).lift_coefficient(alpha, mach, xu[1])


def test_coefficients_checks_mach(xu) -> None:
    with pytest.raises(ArgumentError, match=r"invalid argument mach: got a tensor of shape \(2, 1\)"):
        H.WingedCone(batch_size=B).coefficients(*xu, torch.full((B, 1), 15.0, dtype=torch.float64))


def test_step_refuses_columns(xu) -> None:
    x, u = xu
    with pytest.raises(ArgumentError, match=r"invalid argument x: got an object of type tuple"):
        H.WingedCone(batch_size=B).step(x.unbind(-1), u, 0.002)


@pytest.mark.parametrize("dt", [NAN, INF, 0.0, -0.002, "0.002", torch.tensor(0.002), True, None])
def test_step_dt_must_be_positive_finite(xu, dt) -> None:
    with pytest.raises(ArgumentError, match="invalid argument dt: .*expected a positive finite number of seconds"):
        H.WingedCone(batch_size=B).step(*xu, dt)


@pytest.mark.parametrize("kwargs, key, expected", [
    ({"dtype": torch.float16}, "dtype", "torch.float32 or torch.float64"),
    ({"dtype": torch.bfloat16}, "dtype", "torch.float32 or torch.float64"),
    ({"dtype": torch.int32}, "dtype", "torch.float32 or torch.float64"),
    ({"dtype": "float64"}, "dtype", "torch.float32 or torch.float64"),
    ({"batch_size": 0}, "sim.batch_size", "an integer >= 1"),
    ({"batch_size": 2.0}, "sim.batch_size", "an integer >= 1"),
    ({"batch_size": True}, "sim.batch_size", "an integer >= 1"),
    ({"vehicle": "heavy"}, "vehicle.preset", "one of"),
    ({"vehicle": 3}, "vehicle", "a preset name"),
    ({"seed": -1}, "seed", r"an integer in \[0, 2\*\*63\)"),
    ({"seed": 1.5}, "seed", "an integer"),
    ({"gravity": NAN}, "gravity", "a positive finite number"),
    ({"gravity": -9.8}, "gravity", "a positive finite number"),
    ({"device": "gpu0"}, "device", "a torch.device"),
    ({"aero_corrections": "yes"}, "aero_corrections", "a bool or an AeroCorrections"),
    ({"uncertainty": 0.1}, "uncertainty", "an UncertaintySpec"),
])
def test_winged_cone_constructor_checks(kwargs: dict, key: str, expected: str) -> None:
    with pytest.raises(H.ConfigError, match=rf"invalid config value {key}=.*expected {expected}"):
        H.WingedCone(**kwargs)


def test_nominal_checks_batch_size() -> None:
    with pytest.raises(H.ConfigError, match="sim.batch_size"):
        H.WingedCone(batch_size=3).nominal(0)


@pytest.mark.parametrize("kwargs, key, expected", [
    ({"tol": -1.0}, "trim.tol", "a positive finite number"),
    ({"tol": 0.0}, "trim.tol", "a positive finite number"),
    ({"tol": NAN}, "trim.tol", "a positive finite number"),
    ({"max_iter": 0}, "trim.max_iter", "an integer >= 1"),
    ({"max_iter": 10.0}, "trim.max_iter", "an integer >= 1"),
    ({"mach": 3.0}, "trim.mach", r"a Mach number in \[4, 24\]"),
    ({"mach": 25.0}, "trim.mach", r"a Mach number in \[4, 24\]"),
    ({"mach": INF}, "trim.mach", "a Mach number"),
    ({"mach": "15"}, "trim.mach", "a Mach number"),
    ({"altitude": NAN}, "trim.altitude", r"an altitude in \[-5000, 86000\] m"),
    ({"altitude": 90_000.0}, "trim.altitude", "an altitude"),
    ({"altitude": -6_000.0}, "trim.altitude", "an altitude"),
    ({"bank": "0"}, "trim.bank", "a finite angle"),
    ({"beta": math.radians(12.0)}, "trim.beta", "a finite angle"),
    ({"plant": "light"}, "trim.plant", "a WingedCone or None"),
    ({"check_validity": "no"}, "trim.check_validity", "a bool"),
])
def test_trim_checks_its_arguments(kwargs: dict, key: str, expected: str) -> None:
    with pytest.raises(H.ConfigError, match=rf"invalid config value {key}=.*expected {expected}"):
        H.trim(**kwargs)


@pytest.mark.parametrize("h", ["1000", 1000j, True, torch.tensor([1.0 + 0j]), torch.tensor([True]), object()])
def test_atmosphere_checks_h(h) -> None:
    with pytest.raises(ArgumentError, match="invalid argument h: .*expected a real tensor or number"):
        H.atmosphere(h)


def test_atmosphere_nan_is_still_an_envelope_error() -> None:
    with pytest.raises(H.EnvelopeError, match="altitude"):
        H.atmosphere(NAN)


def _aero_args(**changes: object) -> dict:
    z = torch.zeros(3, dtype=torch.float64)
    args = {"alpha": z + 0.02, "beta": z, "mach": z + 15.0, "delta_left": z, "delta_right": z, "delta_rudder": z}
    return {**args, **changes}


@pytest.mark.parametrize("changes, name, fragment", [
    ({"mach": torch.full((4,), 15.0, dtype=torch.float64)}, "mach", r"shapes \[\(3,\), \(3,\), \(4,\)"),
    ({"mach": torch.tensor([15.0, NAN, 15.0], dtype=torch.float64)}, "mach", "NaN at index 1"),
    ({"beta": INF}, "beta", "got inf; expected finite values"),
    ({"alpha": "2 deg"}, "alpha", "expected a real tensor or number"),
    ({"delta_rudder": torch.zeros(3, dtype=torch.complex128)}, "delta_rudder", "expected a real tensor or number"),
])
def test_aero_coefficients_checks(changes: dict, name: str, fragment: str) -> None:
    with pytest.raises(ArgumentError, match=rf"invalid argument [^:]*\b{name}\b.*{fragment}"):
        H.aero_coefficients(**_aero_args(**changes))


APPROXIMATOR_CASES = [
    (H.RBF, {"n_in": 0}, "approximator.n_in", "an integer >= 1"),
    (H.MLP, {"n_out": 0}, "approximator.n_out", "an integer >= 1"),
    (H.Zero, {"batch_size": 0}, "approximator.batch_size", "an integer >= 1"),
    (H.FullyTunedRBF, {"n_in": 1.5}, "approximator.n_in", "an integer >= 1"),
    (H.MLP, {"dtype": torch.float16}, "approximator.dtype", "torch.float32 or torch.float64"),
    (H.Zero, {"device": "gpu0"}, "approximator.device", "a torch.device"),
    (H.RBF, {"gamma_w": 0.0}, "approximator.gamma_w", "a positive finite number"),
    (H.MLP, {"eta": INF}, "approximator.eta", "a positive finite number"),
    (H.RBF, {"sigma_w": -0.01}, "approximator.sigma_w", "a finite number >= 0"),
    (H.FullyTunedRBF, {"c0": NAN}, "approximator.c0", "a finite number >= 0"),
    (H.RBF, {"centres_per_dim": 0}, "approximator.centres_per_dim", "an integer >= 1"),
    (H.RBF, {"centres_per_dim": 2.5}, "approximator.centres_per_dim", "an integer >= 1"),
    (H.RBF, {"width": NAN}, "approximator.width", "a positive finite number"),
    (H.FullyTunedRBF, {"gamma_c": -1.0}, "approximator.gamma_c", "a positive finite number"),
    (H.FullyTunedRBF, {"min_width": INF}, "approximator.min_width", "a positive finite number"),
    (H.FullyTunedRBF, {"sigma_s": -1.0}, "approximator.sigma_s", "a finite number >= 0"),
    (H.MLP, {"hidden": 0}, "approximator.hidden", "an integer >= 1"),
    (H.MLP, {"gamma_v": 0.0}, "approximator.gamma_v", "a positive finite number"),
    (H.MLP, {"sigma_v": -0.1}, "approximator.sigma_v", "a finite number >= 0"),
    (H.MLP, {"init_scale": NAN}, "approximator.init_scale", "a finite number >= 0"),
    (H.MLP, {"seed": -1}, "approximator.seed", "an integer"),
]


@pytest.mark.parametrize("cls, kwargs, key, expected", APPROXIMATOR_CASES,
                         ids=[f"{c.__name__}-{next(iter(k))}" for c, k, _, _ in APPROXIMATOR_CASES])
def test_approximator_constructor_checks(cls, kwargs: dict, key: str, expected: str) -> None:
    args = {"n_in": 2, "n_out": 1, "batch_size": 1, **kwargs}
    with pytest.raises(H.ConfigError, match=rf"invalid config value {key}=.*expected {expected}"):
        cls(**args)


# --- valid inputs still work ------------------------------------------------------------------------------------
def test_valid_inputs_still_work(xu) -> None:
    x, u = xu
    plant = H.WingedCone(batch_size=B)
    dx = plant.derivatives(x, u)
    assert dx.shape == (B, 12) and bool(torch.isfinite(dx).all())
    named = plant.derivatives(H.VehicleState(*x.unbind(-1)), H.ControlInput(*u.unbind(-1)))
    assert isinstance(named, H.VehicleState)  # the form it was given
    torch.testing.assert_close(H.stacked(named), dx, rtol=0, atol=0)
    assert plant.step(x, u[:1], np.float64(0.002)).shape == (B, 12)  # an input of batch 1 is broadcast
    assert plant.control_effectiveness(x, u).shape == (B, 3, 3)
    p32 = H.WingedCone(batch_size=B, dtype=torch.float32)
    assert p32.step(x.float(), u.float(), 0.002).dtype == torch.float32
    one = H.WingedCone()  # one environment evaluated at several states, as tests of the fits do
    assert one.coefficients(x, u, torch.full((B,), 15.0, dtype=torch.float64))["CL"].shape == (B,)
    assert H.trim(tol=1e-9, max_iter=np.int64(30), mach=np.float64(15.0), altitude=33_528).max_residual() < 1e-8
    assert H.atmosphere(np.array([0.0, 1000.0]))["density"].shape == (2,)
    assert H.atmosphere(11_000)["density"].dtype == torch.get_default_dtype()
    assert H.aero_coefficients(0.02, 0.0, 15.0, -0.1, -0.1, 0.0)["CL"].shape == ()
    for cls in (H.RBF, H.FullyTunedRBF, H.MLP, H.Zero):
        net = cls(2, 1, 3, gamma_w=np.float64(1.0), dtype=torch.float32)
        assert net(torch.zeros(3, 2)).shape == (3, 1)


def test_argument_error_pickles_and_is_a_value_error() -> None:
    err = ArgumentError("u", "a tensor of shape (2, 5)", "a tensor [B, 4]")
    back = pickle.loads(pickle.dumps(err))
    assert isinstance(back, (H.HsuavError, ValueError)) and str(back) == str(err)
    assert (back.name, back.got, back.expected) == ("u", "a tensor of shape (2, 5)", "a tensor [B, 4]")


# --- the closed loop pays for no check ------------------------------------------------------------------------
def test_columns_are_not_checked(xu) -> None:
    """The closed loop passes states as columns: no check (and no host synchronisation) runs, even on NaN."""
    x, u = xu
    plant = H.WingedCone(batch_size=B)
    cols = _poke(x, 0, 3, NAN).unbind(-1)
    assert bool(plant.forces_moments(cols, u.unbind(-1))["L"].isnan()[0])
    plant.outside_fit_range(cols, u.unbind(-1))


def test_simulate_runs_no_argument_check(monkeypatch) -> None:
    def refuse(*args, **kwargs):
        raise AssertionError("an argument check ran inside the closed loop")

    for name in ("signal", "finite", "batch"):
        monkeypatch.setattr(_checks, name, refuse)
    r = H.simulate({"scenario": {"duration": 0.1}, "sim": {"batch_size": 2, "log_dt": 0.02}})
    assert bool(torch.isfinite(r.signals["x"]).all())
