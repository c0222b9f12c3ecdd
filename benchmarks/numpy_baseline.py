"""A straightforward per-environment NumPy implementation of the closed loop (the baseline).

What a user would otherwise write: one environment at a time, plain NumPy float64, the same
mathematics as the package (US-1976 atmosphere, the printed Keshmiri fits compiled from their text,
wind-axis equations, actuators, RK4 with zero-order hold, the attitude-mode dynamic surface
controller with MLP approximators in steps 2 and 3 and the PI speed loop). Control derivatives come
from complex-step differentiation of the fits, which is exact to round-off for polynomials. It is
kept independent of the package's implementation so that ``tests/test_numpy_baseline.py`` can check
one against the other (to 1e-9 in float64) and ``closed_loop_throughput.py`` can time both.
"""

from __future__ import annotations

import math

import numpy as np

from hsuav_torch.vehicle.aero import _BASIC, _ELEVON, _LEFT_SIGN, _RUDDER  # the printed fits, as text

G0, R0, R_AIR, GAMMA = 9.80665, 6_356_766.0, 8314.32 / 28.9644, 1.4
D2R = math.pi / 180.0
_HB = [0.0, 11_000.0, 20_000.0, 32_000.0, 47_000.0, 51_000.0, 71_000.0]
_LB = [-0.0065, 0.0, 0.001, 0.0028, 0.0, -0.0028, -0.0020]


def _compile(text: str, args: str):
    return eval(f"lambda {args}: " + " ".join(text.split()).replace("^", "**"))  # noqa: S307


BASIC = {k: _compile(v, "a, M") for k, v in _BASIC.items()}
ELEVON = {k: _compile(v, "a, M, d") for k, v in _ELEVON.items()}
RUDDER = {k: _compile(v, "a, M, d") for k, v in _RUDDER.items()}
COEFFS = ("CL", "CD", "CY", "Cl", "Cm", "Cn")


def _bases():
    tb, pb = [288.15], [101_325.0]
    for i in range(6):
        dh = _HB[i + 1] - _HB[i]
        t1 = tb[i] + _LB[i] * dh
        pb.append(pb[i] * (math.exp(-G0 * dh / (R_AIR * tb[i])) if _LB[i] == 0 else (tb[i] / t1) ** (G0 / (R_AIR * _LB[i]))))
        tb.append(t1)
    return tb, pb


_TB, _PB = _bases()


def atmosphere(h: float) -> tuple[float, float]:
    """(density kg/m^3, speed of sound m/s), US-1976 below 80 km."""
    H = R0 * h / (R0 + h)
    i = max(j for j in range(7) if H >= _HB[j]) if H >= 0 else 0
    T = _TB[i] + _LB[i] * (H - _HB[i])
    p = _PB[i] * (math.exp(-G0 * (H - _HB[i]) / (R_AIR * _TB[i])) if _LB[i] == 0 else (_TB[i] / T) ** (G0 / (R_AIR * _LB[i])))
    return p / (R_AIR * T), math.sqrt(GAMMA * R_AIR * T)


class Vehicle:
    """One winged-cone environment: nominal data times the multipliers ``k`` (dict of floats)."""

    def __init__(self, k: dict[str, float], mass=63_500.0, ixx=637_234.0, iyy=6_101_181.0, izz=6_101_181.0,
                 x_cg=4.467, S=334.73, b=18.288, c=24.384):
        self.k = k
        self.m, self.ixx, self.iyy, self.izz = mass * k["mass"], ixx * k["ixx"], iyy * k["iyy"], izz * k["izz"]
        self.x_cg, self.S, self.b, self.c = x_cg * k["x_cg"], S, b, c

    def coefficients(self, alpha, beta, mach, dl, dr, drud, p, q, r, V):
        """Coefficients with the package's default corrections (clip, Cm_dr high-Mach blend)."""
        a = min(max(alpha / D2R, -1.0), 12.0)
        M = min(max(mach, 4.0), 24.0)
        dl, dr, du = (max(min(v / D2R, 20.0), -20.0) for v in (dl, dr, drud))
        k = self.k
        B = {n: f(a, M) for n, f in BASIC.items()}
        ctrl = {n: _LEFT_SIGN[n] * ELEVON[n](a, M, dl) + ELEVON[n](a, M, dr) + RUDDER[n](a, M, du) for n in COEFFS}
        blend = min(max((M - 17.0) * 0.5, 0.0), 1.0)
        ctrl["Cm"] -= blend * RUDDER["Cm"](a, M, 0.0 * du)
        basic = {"CL": B["CLa"], "CD": B["CDa"], "CY": B["CYb"] * beta, "Cl": B["Clb"] * beta, "Cm": B["Cma"],
                 "Cn": B["Cnb"] * beta}
        C = {n: k[f"{n}_basic"] * basic[n] + k[f"{n}_control"] * ctrl[n] for n in COEFFS}
        pb, qc, rb = p * self.b / (2 * V), q * self.c / (2 * V), r * self.b / (2 * V)
        C["Cl"] += k["Cl_damping"] * (B["Clp"] * pb + B["Clr"] * rb)
        C["Cm"] += k["Cm_damping"] * B["Cmq"] * qc
        C["Cn"] += k["Cn_damping"] * (B["Cnp"] * pb + B["Cnr"] * rb)
        return C

    def forces(self, x, u):
        h, V, alpha, beta = x[0], x[3], x[6], x[7]
        rho, a_snd = atmosphere(h)
        qbar, mach = 0.5 * rho * V * V, V / a_snd
        de, da, dr_, phi = u
        C = self.coefficients(alpha, beta, mach, de + da, de - da, dr_, x[9], x[10], x[11], V)
        qs = qbar * self.S
        L, D, Y = qs * C["CL"], qs * C["CD"], qs * C["CY"]
        ct = 0.02576 * phi if phi < 1.0 else 0.0224 + 0.00336 * phi
        T = qs * ct * self.k["thrust"]
        l = qs * self.b * C["Cl"]
        m = qs * self.c * C["Cm"] + self.x_cg * (L * math.cos(alpha) + D * math.sin(alpha))
        n = qs * self.b * C["Cn"] + self.x_cg * Y
        return L, D, Y, T, l, m, n, qbar, mach

    def derivatives(self, x, u, fm=None):
        h, xn, xe, V, gam, chi, al, be, mu, p, q, r = x
        L, D, Y, T, l, m_, n, _, _ = fm or self.forces(x, u)
        m, g = self.m, G0
        sa, ca, sb, cb, sg, cg, sm, cm = (math.sin(al), math.cos(al), math.sin(be), math.cos(be), math.sin(gam),
                                          math.cos(gam), math.sin(mu), math.cos(mu))
        lt, st, mv = L + T * sa, Y - T * ca * sb, m * V
        return np.array([
            V * sg, V * cg * math.cos(chi), V * cg * math.sin(chi),
            (T * ca * cb - D) / m - g * sg,
            (lt * cm - st * sm) / mv - g * cg / V,
            (lt * sm + st * cm) / (mv * cg),
            q - sb / cb * (p * ca + r * sa) + (-lt + m * g * cg * cm) / (mv * cb),
            p * sa - r * ca + (st + m * g * cg * sm) / mv,
            (p * ca + r * sa) / cb + lt * (sg / cg * sm + sb / cb) / mv + st * sg / cg * cm / mv - g * cg * cm * sb / cb / V,
            ((self.iyy - self.izz) * q * r + l) / self.ixx,
            ((self.izz - self.ixx) * p * r + m_) / self.iyy,
            ((self.ixx - self.iyy) * p * q + n) / self.izz,
        ])

    def b2(self, x, u):
        """d[p, q, r]_dot / d[de, da, dr] by complex step on the moment coefficients (exact for polynomials)."""
        h, V, alpha = x[0], x[3], x[6]
        rho, a_snd = atmosphere(h)
        qs = 0.5 * rho * V * V * self.S
        mach = V / a_snd
        out = np.zeros((3, 3))
        step = 1e-30
        for j in range(3):
            du = [0.0, 0.0, 0.0]
            du[j] = 1j * step
            de, da, dr_ = u[0] + du[0], u[1] + du[1], u[2] + du[2]
            C = self._complex_coefficients(alpha, x[7], mach, de + da, de - da, dr_)
            dC = {n: C[n].imag / step for n in COEFFS}
            out[0, j] = qs * self.b * dC["Cl"] / self.ixx
            out[1, j] = qs * (self.c * dC["Cm"] + self.x_cg * (dC["CL"] * math.cos(alpha) + dC["CD"] * math.sin(alpha))) / self.iyy
            out[2, j] = qs * (self.b * dC["Cn"] + self.x_cg * dC["CY"]) / self.izz
        return out

    def _complex_coefficients(self, alpha, beta, mach, dl, dr, du):
        a = min(max(alpha / D2R, -1.0), 12.0)
        M = min(max(mach, 4.0), 24.0)
        # A surface beyond the fits' +-20 deg is clipped there: its derivative is zero.
        clip = lambda v: complex(v.real / D2R, v.imag / D2R) if abs(v.real / D2R) <= 20.0 else \
            complex(max(min(v.real / D2R, 20.0), -20.0), 0.0)  # noqa: E731
        dl, dr, du = clip(complex(dl)), clip(complex(dr)), clip(complex(du))
        k = self.k
        return {n: k[f"{n}_control"] * (_LEFT_SIGN[n] * ELEVON[n](a, M, dl) + ELEVON[n](a, M, dr) + RUDDER[n](a, M, du))
                for n in COEFFS}



def expm(a: np.ndarray) -> np.ndarray:
    """Matrix exponential by scaling and squaring of a Taylor series (small matrices)."""
    norm = np.abs(a).sum(axis=1).max()
    s = max(0, int(math.ceil(math.log2(norm))) + 1) if norm > 0.5 else 0
    b = a / 2 ** s
    out, term = np.eye(a.shape[0]), np.eye(a.shape[0])
    for i in range(1, 25):
        term = term @ b / i
        out = out + term
    for _ in range(s):
        out = out @ out
    return out


class MLP:
    """Two-layer network with the package's adaptive laws (sigma-modification), one environment."""

    def __init__(self, V0: np.ndarray, n_out: int, gw=10.0, gv=1.0, sw=0.01, sv=0.01, c0=0.5, eta=1.0):
        self.V, self.W = V0.copy(), np.zeros((V0.shape[1], n_out))
        self.gw, self.gv, self.sw, self.sv, self.c0, self.eta = gw, gv, sw, sv, c0, eta

    def _h(self, X):
        xb = np.append(X, 1.0)
        a = xb @ self.V
        S = 1.0 / (1.0 + np.exp(-a))
        return xb, a, S, S * (1 - S)

    def out_and_robust(self, X, z):
        xb, a, S, dS = self._h(X)
        gain = (xb @ xb * ((dS[:, None] * self.W) ** 2).sum() + ((dS * a) ** 2).sum() + self.c0) / self.eta
        return S @ self.W, z * gain

    def adapt(self, X, z, dt):
        xb, a, S, dS = self._h(X)
        wz = self.W @ z
        dW = self.gw * dt * (np.outer(S - dS * a, z) - self.sw * self.W)
        dV = self.gv * dt * (np.outer(xb, dS * wz) - self.sv * self.V)
        self.W += dW
        self.V += dV


class ClosedLoop:
    """Plant + actuators + attitude-mode DSC controller for one environment (the package's defaults)."""

    def __init__(self, k: dict[str, float], x0, u0, V0_loop2, V0_loop3, dt=0.002, k2=11.0, k3=13.0, tau3=0.02,
                 k_v=0.5, k_vi=0.05, omega=2.0, zeta=1.0, tau_act=0.018, rate_max=573.0 * D2R, dmax=20.0 * D2R,
                 eng_zeta=0.7, eng_omega=5.0, phi_lim=(0.0, 1.5)):
        self.true = Vehicle(k)
        self.nom = Vehicle({n: 1.0 for n in k})
        self.dt, self.k2, self.k3, self.tau3, self.k_v, self.k_vi = dt, k2, k3, tau3, k_v, k_vi
        self.tau_act, self.rate_max, self.dmax = tau_act, rate_max, dmax
        self.eng_zeta, self.eng_omega, self.phi_lim = eng_zeta, eng_omega, phi_lim
        x0, u0 = np.asarray(x0, float), np.asarray(u0, float)
        self.trim_alpha, self.trim_de, self.V_c = x0[6], u0[0], x0[3]
        self.s = np.concatenate((x0, [u0[0] + u0[1], u0[0] - u0[1], u0[2], u0[3], 0.0]))
        self.net2 = MLP(V0_loop2, 3, c0=0.5)
        self.net3 = MLP(V0_loop3, 3, c0=2.0)
        A = np.array([[0.0, 1.0, 0.0], [-omega ** 2, -2 * zeta * omega, omega ** 2], [0.0, 0.0, 0.0]])
        self.Phi = expm(A * dt)
        self.xr, self.vr = x0[6:9].copy(), np.zeros(3)
        self.x3d = None
        self.v_int = 0.0

    def output(self, xa):
        return np.array([0.5 * (xa[0] + xa[1]), 0.5 * (xa[0] - xa[1]), xa[2], min(max(xa[3], self.phi_lim[0]), self.phi_lim[1])])

    def f(self, s, uc):
        x, xa = s[:12], s[12:]
        dx = self.true.derivatives(x, self.output(xa))
        cmd = np.clip(np.array([uc[0] + uc[1], uc[0] - uc[1], uc[2]]), -self.dmax, self.dmax)
        rates = np.clip((cmd - xa[:3]) / self.tau_act, -self.rate_max, self.rate_max)
        w = self.eng_omega
        phi_c = min(max(uc[3], self.phi_lim[0]), self.phi_lim[1])
        return np.concatenate((dx, rates, [xa[4], w * w * (phi_c - xa[3]) - 2 * self.eng_zeta * w * xa[4]]))

    def control(self, x, u0, x2c):
        al, be = x[6], x[7]
        sa, ca, sb, cb = math.sin(al), math.cos(al), math.sin(be), math.cos(be)
        b1 = np.array([[-ca * sb / cb, 1.0, -sa * sb / cb], [sa, 0.0, -ca], [ca / cb, 0.0, sa / cb]])
        b1inv = np.array([[0.0, sa, ca * cb], [1.0, 0.0, sb], [0.0, -ca, sa * cb]])
        fm = self.nom.forces(x, u0)
        dx = self.nom.derivatives(x, u0, fm)
        z2 = x[6:9] - self.xr
        f2 = dx[6:9] - b1 @ x[9:12]
        X2 = np.array([(al - self.trim_alpha) / 0.035, be / 0.0175, x[8] / 0.35])
        n2, r2 = self.net2.out_and_robust(X2, z2)
        x3bar = b1inv @ (-self.k2 * z2 - f2 + self.vr - n2 - r2)
        if self.x3d is None:
            self.x3d = x3bar.copy()
        x3d_dot = (x3bar - self.x3d) / self.tau3
        z3 = x[9:12] - self.x3d
        X3 = np.array([(al - self.trim_alpha) / 0.035, be / 0.0175, (u0[0] - self.trim_de) / 0.087])
        n3, v3 = self.net3.out_and_robust(X3, z3)
        rhs = -self.k3 * z3 - dx[9:12] + x3d_dot - b1.T @ z2 - n3 - v3
        surf = u0[:3] + np.linalg.solve(self.nom.b2(x, u0), rhs)
        L, D, Y, T, _, _, _, qbar, _ = fm
        zv = x[3] - self.V_c
        thrust_d = (D + self.nom.m * (-self.k_v * zv - self.k_vi * self.v_int + G0 * math.sin(x[4]))) / (ca * cb)
        ct = thrust_d / (qbar * self.nom.S)
        phi = ct / 0.02576 if ct < 0.02576 else (ct - 0.0224) / 0.00336
        self.net2.adapt(X2, z2, self.dt)
        self.net3.adapt(X3, z3, self.dt)
        xr = self.Phi[0, 0] * self.xr + self.Phi[0, 1] * self.vr + self.Phi[0, 2] * x2c
        self.vr = self.Phi[1, 0] * self.xr + self.Phi[1, 1] * self.vr + self.Phi[1, 2] * x2c
        self.xr = xr
        self.x3d = self.x3d + (1.0 - math.exp(-self.dt / self.tau3)) * (x3bar - self.x3d)
        self.v_int += zv * self.dt
        return np.append(surf, phi)

    def step(self, x2c) -> np.ndarray:
        """One 2 ms controller period and RK4 plant step; returns the new state [17]."""
        s, dt = self.s, self.dt
        uc = self.control(s[:12], self.output(s[12:]), np.asarray(x2c, float))
        k1 = self.f(s, uc)
        k2 = self.f(s + 0.5 * dt * k1, uc)
        k3 = self.f(s + 0.5 * dt * k2, uc)
        k4 = self.f(s + dt * k3, uc)
        self.s = s + dt / 6.0 * (k1 + 2.0 * (k2 + k3) + k4)
        return self.s
