"""Dynamic surface backstepping controller with adaptive neural approximators, batched (DESIGN.md s. 3).

Step 1 (flight-path mode): [gamma, chi] errors -> desired path rates -> nominal nonaffine inversion
(mu_d from the lift direction, alpha_d by Newton on the nominal lift) + N1 + r1 -> x_bar_2d, filtered
by tau2. Step 2: x_bar_3d = b1^-1 (-k2 z2 - f2,nom + x2d_dot - N2 - r2), filtered by tau3.
Step 3: u = u0 + b2,nom^-1 (-k3 z3 - f3,nom + x3d_dot - b1^T z2 - N3 - v3). A PI speed loop sets the
throttle through the nominal thrust and drag. The nominal model is the plant with nominal
parameters; every quantity is a [B, ...] tensor and every approximator adapts per environment.
"""

from __future__ import annotations

import math
from dataclasses import asdict
from typing import Callable

import torch
from torch import Tensor, nn

from ..approximators import Approximator, get_approximator
from ..config import ControllerConfig, LoopApproximatorConfig
from ..fast_path import small_sum
from ..vehicle.dynamics import WingedCone
from ..vehicle.actuators import surfaces_beyond
from ..vehicle.trim import TrimResult
from .filters import FirstOrderFilter, SecondOrderPrefilter

__all__ = ["DynamicSurfaceController", "FEATURES", "b1_matrix", "b1_inverse", "matvec", "solve3",
           "throttle_for_thrust_coefficient"]


def b1_matrix(alpha: Tensor, beta: Tensor) -> Tensor:
    """b1 [B, 3, 3] with [alpha, beta, mu]_dot = f2 + b1 [p, q, r] (DESIGN.md s. 1; det = -1/cos beta)."""
    sa, ca, sb, cb = torch.sin(alpha), torch.cos(alpha), torch.sin(beta), torch.cos(beta)
    tb, z, o = sb / cb, torch.zeros_like(alpha), torch.ones_like(alpha)
    return torch.stack((torch.stack((-ca * tb, o, -sa * tb), -1), torch.stack((sa, z, -ca), -1),
                        torch.stack((ca / cb, z, sa / cb), -1)), -2)


def b1_inverse(alpha: Tensor, beta: Tensor) -> Tensor:
    """Closed-form inverse of :func:`b1_matrix` [B, 3, 3]."""
    sa, ca, sb, cb = torch.sin(alpha), torch.cos(alpha), torch.sin(beta), torch.cos(beta)
    z, o = torch.zeros_like(alpha), torch.ones_like(alpha)
    return torch.stack((torch.stack((z, sa, ca * cb), -1), torch.stack((o, z, sb), -1),
                        torch.stack((z, -ca, sa * cb), -1)), -2)


def matvec(m: Tensor, v: Tensor) -> Tensor:
    """m v for a batch of small matrices m [B, n, k] and vectors v [B, k] -> [B, n], elementwise (fusable)."""
    return small_sum(m * v.unsqueeze(-2), -1)


def solve3(a: Tensor, b: Tensor) -> Tensor:
    """x with a x = b for a [B, 3, 3], b [B, 3], in closed form (adjugate over determinant), and 0 where a is
    singular or not finite. Elementwise, so it fuses with the rest of the step (no batched LAPACK call)."""
    r0, r1, r2 = a.unbind(-2)
    c0, c1, c2 = torch.linalg.cross(r1, r2), torch.linalg.cross(r2, r0), torch.linalg.cross(r0, r1)
    det = small_sum(r0 * c0, -1, keepdim=True)
    x = (c0 * b[:, 0:1] + c1 * b[:, 1:2] + c2 * b[:, 2:3]) / torch.where(det == 0, torch.ones_like(det), det)
    ok = (det != 0) & torch.isfinite(small_sum(x, -1, keepdim=True))
    return torch.where(ok, x, torch.zeros_like(x))


def throttle_for_thrust_coefficient(ct: Tensor) -> Tensor:
    """Inverse of the Wang-Stengel C_T(phi) (:func:`~hsuav_torch.vehicle.propulsion.thrust_coefficient`)."""
    return torch.where(ct < 0.02576, ct / 0.02576, (ct - 0.0224) / 0.00336)


# Approximator input features: name -> f(context) [B]. Deviations from the nominal trim, in SI units.
FEATURES: dict[str, Callable[[dict[str, Tensor]], Tensor]] = {
    "alpha": lambda c: c["x"][:, 6] - c["trim_alpha"],
    "beta": lambda c: c["x"][:, 7],
    "mu": lambda c: c["x"][:, 8],
    "p": lambda c: c["x"][:, 9],
    "q": lambda c: c["x"][:, 10],
    "r": lambda c: c["x"][:, 11],
    "V": lambda c: c["x"][:, 3] - c["trim_V"],
    "delta_e": lambda c: c["u0"][:, 0] - c["trim_u"][:, 0],
    "delta_a": lambda c: c["u0"][:, 1],
    "delta_r": lambda c: c["u0"][:, 2],
    "z_gamma": lambda c: c["z1"][:, 0],
    "z_chi": lambda c: c["z1"][:, 1],
    "z_alpha": lambda c: c["z2"][:, 0],
    "z_beta": lambda c: c["z2"][:, 1],
    "z_mu": lambda c: c["z2"][:, 2],
}


def _build(cfg: LoopApproximatorConfig, n_out: int, batch: int, seed: int, dtype: torch.dtype,
           device: torch.device) -> Approximator:
    cls = get_approximator(cfg.kind)
    kw = {k: v for k, v in asdict(cfg).items() if k not in ("kind", "inputs", "scales", "freeze_on_saturation")}
    common = {"gamma_w", "sigma_w", "modification", "normalize", "eta", "c0", "robust"}
    extra = {"mlp": {"hidden", "activation", "gamma_v", "sigma_v", "init_scale"},
             "rbf": {"centres_per_dim", "width"},
             "rbf_full": {"centres_per_dim", "width", "gamma_c", "sigma_c", "gamma_s", "sigma_s"},
             "none": set()}[cfg.kind]
    kw = {k: v for k, v in kw.items() if k in common | extra}
    if cfg.kind == "mlp":
        kw["seed"] = seed
    return cls(len(cfg.inputs), n_out, batch, dtype=dtype, device=device, **kw)


class DynamicSurfaceController(nn.Module):
    """The paper's controller for a batch of B environments.

    Parameters
    ----------
    model : WingedCone with nominal parameters (multipliers 1) and batch B: what the controller knows.
    cfg : ControllerConfig.  approximators : dict loop1/loop2/loop3 -> LoopApproximatorConfig.
    mode : ``"attitude"`` (commands [alpha, beta, mu]) or ``"flight_path"`` (commands [gamma, chi]).
    trim : TrimResult of the nominal vehicle (B = 1) at the scenario's flight condition.
    max_deflection : rad, actuator position limit (for the saturation mask).
    seed : int, seeds the MLP initial hidden weights.

    Call :meth:`reset` with the initial measurement, then :meth:`step` once per controller period.
    """

    def __init__(self, model: WingedCone, cfg: ControllerConfig, approximators: dict[str, LoopApproximatorConfig],
                 trim: TrimResult, max_deflection: float, mode: str = "attitude", seed: int = 0) -> None:
        super().__init__()
        self.model, self.cfg = model, cfg
        B, dt, dev = model.batch_size, model.dtype, model.device
        self.loop_cfg = approximators
        self.approx = nn.ModuleDict({
            "loop1": _build(approximators["loop1"], 2, B, seed, dt, dev),
            "loop2": _build(approximators["loop2"], 3, B, seed + 1, dt, dev),
            "loop3": _build(approximators["loop3"], 3, B, seed + 2, dt, dev),
        })
        self._scales = {k: torch.tensor(list(c.scales), dtype=dt, device=dev) for k, c in approximators.items()}
        self.max_deflection = float(max_deflection)
        self.ctx = {"trim_alpha": trim.alpha.to(dev, dt), "trim_V": trim.x[:, 3].to(dev, dt),
                    "trim_u": trim.u.to(dev, dt)}
        if mode not in ("attitude", "flight_path"):
            raise ValueError(f"controller mode {mode!r}: expected 'attitude' or 'flight_path'")
        self.flight_path = mode == "flight_path"
        self.prefilter = SecondOrderPrefilter(cfg.prefilter_omega, cfg.prefilter_zeta)
        self.filter2 = FirstOrderFilter(cfg.tau2)
        self.filter3 = FirstOrderFilter(cfg.tau3)
        self.delta_bar = FirstOrderFilter(cfg.tau_delta)

    def model_terms(self, x: Tensor, u0: Tensor) -> tuple[dict[str, Tensor], Tensor, Tensor]:
        """Nominal forces and moments, state derivative [B, 12] and b2 [B, 3, 3] at (x, u0)."""
        fm = self.model.forces_moments(x, u0)
        return fm, self.model.derivatives_from_forces(x, fm), self.model.control_effectiveness(x, u0)

    # --- setup --------------------------------------------------------------------------------------
    def reset(self, x: Tensor, u0: Tensor) -> None:
        """Initialise references at the measured state x [B, 12] and deflections u0 [B, 4]."""
        B = x.shape[0]
        ref0 = x[:, 4:6] if self.flight_path else x[:, 6:9]
        self.prefilter.reset(ref0)
        self.filter2.x = self.filter3.x = None
        self.delta_bar.x = u0.clone()
        self.alpha_d = x[:, 6].clone()
        self.mu_d = x[:, 8].clone()
        self.v_int = torch.zeros(B, dtype=x.dtype, device=x.device)
        self.chi_cmd_prev: Tensor | None = None

    def features(self, loop: str, ctx: dict[str, Tensor]) -> Tensor:
        """Scaled approximator input X [B, n_in] of ``loop``."""
        cols = [FEATURES[name](ctx) for name in self.loop_cfg[loop].inputs]
        return torch.stack(cols, dim=-1) / self._scales[loop]

    # --- the control law -------------------------------------------------------------------------------
    def _inversion(self, x: Tensor, a: Tensor, fm: dict[str, Tensor], u_bar: Tensor) -> tuple[Tensor, Tensor]:
        """Nominal nonaffine inversion: desired path rates a [B, 2] -> (alpha_d, mu_d) [B] (DESIGN.md s. 3)."""
        m, g, V, gam = self.model.mass, self.model.gravity, x[:, 3], x[:, 4]
        y1 = m * V * a[:, 0] + m * g * torch.cos(gam)
        y2 = m * V * torch.cos(gam) * a[:, 1]
        mu_max = math.radians(self.cfg.mu_max_deg)
        small = y1.abs() < 1e-3 * m * g  # near A -> 0 the bank is undefined: hold it
        mu_d = torch.where(small, self.mu_d, torch.atan(y2 / torch.where(small, torch.ones_like(y1), y1)))
        mu_d = mu_d.clamp(-mu_max, mu_max)
        lift_needed = y1 / torch.cos(mu_d)  # signed: negative lift is allowed
        qs, thrust, mach = fm["qbar"] * self.model.s_ref, fm["T"], fm["mach"]
        alpha = self.alpha_d
        for _ in range(self.cfg.newton_iterations):
            cl, dcl = self.model.lift_coefficient(alpha, mach, u_bar)
            f = qs * cl + thrust * torch.sin(alpha) - lift_needed
            df = qs * dcl + thrust * torch.cos(alpha)
            alpha = alpha - f / torch.where(df.abs() > 1e-9, df, torch.ones_like(df))
        cl, _ = self.model.lift_coefficient(alpha, mach, u_bar)
        resid = (qs * cl + thrust * torch.sin(alpha) - lift_needed).abs()
        ok = torch.isfinite(alpha) & (resid < 1e-6 * m * g + 1e-3 * lift_needed.abs())
        alpha = torch.where(ok, alpha, self.alpha_d)  # fall back to the previous value
        alpha = alpha.clamp(math.radians(self.cfg.alpha_min_deg), math.radians(self.cfg.alpha_max_deg))
        return alpha, mu_d

    def step(self, x: Tensor, u0: Tensor, cmd: dict[str, Tensor], dt: float) -> tuple[Tensor, dict[str, Tensor]]:
        """One controller period.

        Parameters
        ----------
        x : Tensor [B, 12], measured state.  u0 : Tensor [B, 4], measured actuator outputs.
        cmd : dict with ``x2c`` [B, 3] (alpha, beta, mu commands, rad; attitude mode) or ``x1c`` [B, 2]
            (gamma, chi, rad) and ``beta_c`` [B] (flight-path mode), and ``V_c`` [B] (m/s).
        dt : float, controller period (s).

        Returns
        -------
        u_cmd : Tensor [B, 4], actuator commands [de, da, dr (rad), phi].
        telemetry : dict of Tensor, the loop's signals (references, z1, z2, z3, approximator outputs, ...).
        """
        c, model = self.cfg, self.model
        x2, x3 = x[:, 6:9], x[:, 9:12]
        fm, dx, b2 = self.model_terms(x, u0)
        b1 = b1_matrix(x[:, 6], x[:, 7])
        u_bar, _ = self.delta_bar.output(u0)
        ctx = {**self.ctx, "x": x, "u0": u0, "z1": x.new_zeros(x.shape[0], 2)}
        tel: dict[str, Tensor] = {}
        if self.flight_path:
            ref1, ref1_dot = self.prefilter.x, self.prefilter.v
            z1 = x[:, 4:6] - ref1
            z1 = torch.stack((z1[:, 0], torch.remainder(z1[:, 1] + math.pi, 2 * math.pi) - math.pi), -1)
            ctx["z1"] = z1
            a = ref1_dot - c.k1 * z1
            alpha_d, mu_d = self._inversion(x, a, fm, u_bar)
            self.alpha_d, self.mu_d = alpha_d, mu_d
            X1 = self.features("loop1", ctx)
            n1 = self.approx["loop1"](X1)
            r1 = self.approx["loop1"].robust(X1, -z1)  # eq. 15: r1 = -z1 (...)/eta
            x2_bar = torch.stack((alpha_d + n1[:, 0] + r1[:, 0], cmd["beta_c"], mu_d + n1[:, 1] + r1[:, 1]), -1)
            x2d, x2d_dot = self.filter2.output(x2_bar)
            tel.update(ref1=ref1, ref1_dot=ref1_dot, z1=z1, N1=n1, r1=r1, x2_bar=x2_bar)
            self.approx["loop1"].adapt(X1, -z1, dt)  # eq. 16: W1_dot = Gamma (-S z1 - sigma W1)
        else:
            x2d, x2d_dot = self.prefilter.x, self.prefilter.v
        z2 = x2 - x2d
        ctx["z2"] = z2
        f2 = dx[:, 6:9] - matvec(b1, x3)
        X2 = self.features("loop2", ctx)
        n2, r2 = self.approx["loop2"](X2), self.approx["loop2"].robust(X2, z2)
        x3_bar = matvec(b1_inverse(x[:, 6], x[:, 7]), -c.k2 * z2 - f2 + x2d_dot - n2 - r2)
        x3d, x3d_dot = self.filter3.output(x3_bar)
        z3 = x3 - x3d
        X3 = self.features("loop3", ctx)
        n3, v3 = self.approx["loop3"](X3), self.approx["loop3"].robust(X3, z3)
        rhs = -c.k3 * z3 - dx[:, 9:12] + x3d_dot - matvec(b1.transpose(-1, -2), z2) - n3 - v3
        surfaces = u0[:, :3] + solve3(b2, rhs)
        # Speed: PI through the nominal thrust and drag, V_dot = (T cos a cos b - D)/m - g sin gamma.
        zv = x[:, 3] - cmd["V_c"]
        v_dot_d = -c.k_v * zv - c.k_vi * self.v_int
        thrust_d = (fm["D"] + model.mass * (v_dot_d + model.gravity * torch.sin(x[:, 4]))) / (
            torch.cos(x[:, 6]) * torch.cos(x[:, 7]))
        phi_c = throttle_for_thrust_coefficient(thrust_d / (fm["qbar"] * model.s_ref))
        u_cmd = torch.cat((surfaces, phi_c.unsqueeze(-1)), -1)
        # Adaptation, frozen per environment while a surface saturates if so configured.
        sat = self._saturated(surfaces)
        for loop, X, z in (("loop2", X2, z2), ("loop3", X3, z3)):
            active = ~sat if self.loop_cfg[loop].freeze_on_saturation else None
            self.approx[loop].adapt(X, z, dt, active)
        # Advance the filters and the integrator over the period.
        if self.flight_path:
            self.filter2.advance(x2_bar, dt)
            x1c = cmd["x1c"]
            self.prefilter.advance(x1c, dt)
        else:
            self.prefilter.advance(cmd["x2c"], dt)
        self.filter3.advance(x3_bar, dt)
        self.delta_bar.advance(u0, dt)
        self.v_int = self.v_int + zv * dt
        tel.update(x2d=x2d, x2d_dot=x2d_dot, z2=z2, x3d=x3d, z3=z3, N2=n2, r2=r2, N3=n3, v3=v3,
                   saturated=sat, b2=b2)
        return u_cmd, tel

    def _saturated(self, surfaces: Tensor) -> Tensor:
        """Bool [B]: any physical surface command beyond the position limit."""
        left, right, rudder = surfaces_beyond(surfaces, self.max_deflection).unbind(-1)
        return left | right | rudder

    def lyapunov(self, tel: dict[str, Tensor]) -> Tensor:
        """Composite Lyapunov value [B]: 1/2 (|z1|^2 + |z2|^2 + |z3|^2) + sum 1/2 tr(W^T Gamma^-1 W)."""
        v = 0.5 * (tel["z2"].pow(2).sum(-1) + tel["z3"].pow(2).sum(-1))
        if "z1" in tel:
            v = v + 0.5 * tel["z1"].pow(2).sum(-1)
        for a in self.approx.values():
            v = v + a.lyapunov_weights()
        return v
