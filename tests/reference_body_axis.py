"""An independent body-axis formulation of the winged-cone rigid body, for cross-checking the plant.

State xb [B, 13] = [xN, xE, zD (m, NED), u, v, w (m/s, body), q0, q1, q2, q3 (NED-to-body
quaternion, scalar first), p, q, r (rad/s)]. Translational equations in body axes with the
velocity cross-product term, quaternion kinematics and Euler's equations. Only the force and moment
*model* (aerodynamics, thrust, moment transfer) is taken from the plant; all kinematics are here.
"""

from __future__ import annotations

import torch
from torch import Tensor

from hsuav_torch.vehicle.dynamics import WingedCone


def _rot2(t: Tensor) -> Tensor:
    c, s, o, z = torch.cos(t), torch.sin(t), torch.ones_like(t), torch.zeros_like(t)
    return torch.stack((torch.stack((c, z, -s), -1), torch.stack((z, o, z), -1), torch.stack((s, z, c), -1)), -2)


def _rot1(t: Tensor) -> Tensor:
    c, s, o, z = torch.cos(t), torch.sin(t), torch.ones_like(t), torch.zeros_like(t)
    return torch.stack((torch.stack((o, z, z), -1), torch.stack((z, c, s), -1), torch.stack((z, -s, c), -1)), -2)


def _rot3(t: Tensor) -> Tensor:
    c, s, o, z = torch.cos(t), torch.sin(t), torch.ones_like(t), torch.zeros_like(t)
    return torch.stack((torch.stack((c, s, z), -1), torch.stack((-s, c, z), -1), torch.stack((z, z, o), -1)), -2)


def c_bw(alpha: Tensor, beta: Tensor) -> Tensor:
    """Wind-to-body direction cosine matrix [B, 3, 3]."""
    return _rot2(alpha) @ _rot3(-beta)


def dcm_from_quat(q: Tensor) -> Tensor:
    """NED-to-body DCM [B, 3, 3] from a scalar-first quaternion [B, 4]."""
    q0, q1, q2, q3 = q.unbind(-1)
    return torch.stack((
        torch.stack((q0 * q0 + q1 * q1 - q2 * q2 - q3 * q3, 2 * (q1 * q2 + q0 * q3), 2 * (q1 * q3 - q0 * q2)), -1),
        torch.stack((2 * (q1 * q2 - q0 * q3), q0 * q0 - q1 * q1 + q2 * q2 - q3 * q3, 2 * (q2 * q3 + q0 * q1)), -1),
        torch.stack((2 * (q1 * q3 + q0 * q2), 2 * (q2 * q3 - q0 * q1), q0 * q0 - q1 * q1 - q2 * q2 + q3 * q3), -1),
    ), -2)


def quat_from_dcm(c: Tensor) -> Tensor:
    """Scalar-first quaternion [B, 4] of a NED-to-body DCM (valid away from a 180 deg rotation)."""
    q0 = 0.5 * torch.sqrt(1.0 + c[:, 0, 0] + c[:, 1, 1] + c[:, 2, 2])
    q1 = (c[:, 1, 2] - c[:, 2, 1]) / (4 * q0)
    q2 = (c[:, 2, 0] - c[:, 0, 2]) / (4 * q0)
    q3 = (c[:, 0, 1] - c[:, 1, 0]) / (4 * q0)
    return torch.stack((q0, q1, q2, q3), -1)


def wind_to_body(x: Tensor) -> Tensor:
    """Body-axis state [B, 13] of a wind-axis state [B, 12]."""
    h, xn, xe, V, gam, chi, alpha, beta, mu = x[:, :9].unbind(-1)
    cbn = c_bw(alpha, beta) @ _rot1(mu) @ _rot2(gam) @ _rot3(chi)
    vb = V.unsqueeze(-1) * torch.stack((torch.cos(alpha) * torch.cos(beta), torch.sin(beta),
                                        torch.sin(alpha) * torch.cos(beta)), -1)
    return torch.cat((torch.stack((xn, xe, -h), -1), vb, quat_from_dcm(cbn), x[:, 9:12]), -1)


def body_to_wind(xb: Tensor) -> Tensor:
    """Wind-axis state [B, 12] of a body-axis state [B, 13]."""
    u, v, w = xb[:, 3], xb[:, 4], xb[:, 5]
    V = torch.sqrt(u * u + v * v + w * w)
    alpha = torch.atan2(w, u)
    beta = torch.asin(v / V)
    cwn = c_bw(alpha, beta).transpose(-1, -2) @ dcm_from_quat(xb[:, 6:10])
    gam = -torch.asin(cwn[:, 0, 2])
    chi = torch.atan2(cwn[:, 0, 1], cwn[:, 0, 0])
    mu = torch.atan2(cwn[:, 1, 2], cwn[:, 2, 2])
    return torch.stack((-xb[:, 2], xb[:, 0], xb[:, 1], V, gam, chi, alpha, beta, mu,
                        xb[:, 10], xb[:, 11], xb[:, 12]), -1)


def body_derivatives(plant: WingedCone, xb: Tensor, u: Tensor) -> Tensor:
    """d xb/dt [B, 13]: the plant's forces and moments, body-axis kinematics."""
    x = body_to_wind(xb)
    fm = plant.forces_moments(x, u)
    cbn = dcm_from_quat(xb[:, 6:10])
    vb, omega = xb[:, 3:6], xb[:, 10:13]
    f_wind = torch.stack((-fm["D"], fm["C"], -fm["L"]), -1)
    f_body = (c_bw(x[:, 6], x[:, 7]) @ f_wind.unsqueeze(-1)).squeeze(-1)
    f_body = f_body + torch.stack((fm["T"], torch.zeros_like(fm["T"]), torch.zeros_like(fm["T"])), -1)
    g_body = cbn[:, :, 2] * plant.gravity
    vb_dot = f_body / plant.mass.unsqueeze(-1) + g_body - torch.linalg.cross(omega, vb)
    pos_dot = (cbn.transpose(-1, -2) @ vb.unsqueeze(-1)).squeeze(-1)
    q0, q1, q2, q3 = xb[:, 6:10].unbind(-1)
    p, q, r = omega.unbind(-1)
    quat_dot = 0.5 * torch.stack((-p * q1 - q * q2 - r * q3, p * q0 + r * q2 - q * q3,
                                  q * q0 - r * q1 + p * q3, r * q0 + q * q1 - p * q2), -1)
    inertia = torch.stack((plant.ixx, plant.iyy, plant.izz), -1)
    moments = torch.stack((fm["l"], fm["m"], fm["n"]), -1)
    omega_dot = (moments - torch.linalg.cross(omega, inertia * omega)) / inertia
    return torch.cat((pos_dot, vb_dot, quat_dot, omega_dot), -1)
