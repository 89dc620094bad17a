"""Analytic linearisation of the nonlinear model (section 3.1.2, eqs 3.10, 3.11, 4.5-4.7).

A is 16 x 16 and B is 16 x 4 in the thesis's state order (see `sitl.kernel`), at a general
operating point (state s0, voltages u0). The printed table 4.1 is wrong in places (thesis-notes
errata 1-3, 8) and its position rows assume psi = theta = phi = 0; the matrices here are the
exact Jacobian of `sitl.kernel.deriv`, which the tests check against finite differences.
At hover they reduce to the thesis's hover model: du = -g dtheta, dv = g dphi, and so on.
"""
from __future__ import annotations

import math

import numpy as np

from .airframe import ROTOR_IDENTIFIED, QuadParams

SIGN = np.array([-1.0, 1.0, -1.0, 1.0])  # (-1)^j for rotors j = 1..4


def hover_point(params: QuadParams, yaw: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """(state (16,), voltages (4,)) of the hover equilibrium at the origin with heading ``yaw``."""
    s0 = np.zeros(16)
    s0[10] = yaw
    s0[12:16] = params.hover_omega
    return s0, np.full(4, params.hover_volts)


def _rotor_partials(params: QuadParams, omega: np.ndarray) -> tuple[np.ndarray, float]:
    """(d omega_dot / d omega per rotor (4,), d omega_dot / dU) of the powered rotor model."""
    if params.rotor_model == ROTOR_IDENTIFIED:
        return np.full(4, -params.rotor_lambda), params.rotor_gain
    p = params
    dw = -(p.k_torque * p.k_speed / p.r_armature + 2.0 * p.k_drag * omega + p.b_friction) / p.i_rotor
    return dw, p.k_torque / (p.r_armature * p.i_rotor)


def _rot(phi: float, th: float, psi: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """R_nb = Rz Ry Rx (eq 3.1) and its partial derivatives by phi, theta, psi."""
    c, s = math.cos, math.sin
    rx = np.array([[1, 0, 0], [0, c(phi), -s(phi)], [0, s(phi), c(phi)]])
    ry = np.array([[c(th), 0, s(th)], [0, 1, 0], [-s(th), 0, c(th)]])
    rz = np.array([[c(psi), -s(psi), 0], [s(psi), c(psi), 0], [0, 0, 1]])
    drx = np.array([[0, 0, 0], [0, -s(phi), -c(phi)], [0, c(phi), -s(phi)]])
    dry = np.array([[-s(th), 0, c(th)], [0, 0, 0], [-c(th), 0, -s(th)]])
    drz = np.array([[-s(psi), -c(psi), 0], [c(psi), -s(psi), 0], [0, 0, 0]])
    return rz @ ry @ rx, rz @ ry @ drx, rz @ dry @ rx, drz @ ry @ rx


def linearize(params: QuadParams, s0: np.ndarray, u0: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Jacobians (A (16,16), B (16,4)) of the powered nonlinear model at (s0, u0).

    s0: state in the order of `sitl.kernel` (NED, body velocities, rad, rad/s); u0: motor volts.
    Thrust is differentiated as the cubic of eq 3.6 (the operating point must have T > 0).
    """
    p = params
    s0 = np.asarray(s0, float)
    u, v, w = s0[1], s0[3], s0[5]
    phi, pr, th, q, psi, r = s0[6], s0[7], s0[8], s0[9], s0[10], s0[11]
    om = s0[12:16]
    tdot = np.array([p.thrust_slope(x) for x in om])
    dwd_dw, dwd_du = _rotor_partials(p, om)
    w_r = float(SIGN @ om)
    g = p.gravity
    A = np.zeros((16, 16))
    B = np.zeros((16, 4))
    X, U, Y, V, Z, W, PHI, P, TH, Q, PSI, R = range(12)
    OM = slice(12, 16)

    rot, dphi, dth, dpsi = _rot(phi, th, psi)
    vel_body = np.array([u, v, w])
    for row, k in ((X, 0), (Y, 1), (Z, 2)):
        A[row, [U, V, W]] = rot[k]
        A[row, PHI] = dphi[k] @ vel_body
        A[row, TH] = dth[k] @ vel_body
        A[row, PSI] = dpsi[k] @ vel_body

    sph, cph, sth, cth = math.sin(phi), math.cos(phi), math.sin(th), math.cos(th)
    A[U, [V, W, Q, R, TH]] = [r, -q, -w, v, -g * cth]
    A[V, [U, W, P, R, PHI, TH]] = [-r, pr, w, -u, g * cph * cth, -g * sph * sth]
    A[W, [U, V, P, Q, PHI, TH]] = [q, -pr, -v, u, -g * sph * cth, -g * cph * sth]
    A[W, OM] = -tdot / p.mass

    A[P, Q] = p.i_rotor / p.ixx * w_r + (p.iyy - p.izz) / p.ixx * r
    A[P, R] = (p.iyy - p.izz) / p.ixx * q
    A[P, OM] = p.i_rotor / p.ixx * q * SIGN + p.arm / p.ixx * tdot * np.array([0, 1, 0, -1])
    A[Q, P] = -p.i_rotor / p.iyy * w_r + (p.izz - p.ixx) / p.iyy * r
    A[Q, R] = (p.izz - p.ixx) / p.iyy * pr
    A[Q, OM] = -p.i_rotor / p.iyy * pr * SIGN + p.arm / p.iyy * tdot * np.array([-1, 0, 1, 0])
    A[R, OM] = SIGN * (p.i_rotor * dwd_dw + 2.0 * p.k_drag * om + p.b_friction) / p.izz
    B[R, :] = SIGN * p.i_rotor * dwd_du / p.izz

    tth = sth / cth
    A[PHI, [P, Q, R]] = [1.0, sph * tth, cph * tth]
    A[PHI, PHI] = (cph * q - sph * r) * tth
    A[PHI, TH] = (sph * q + cph * r) / cth**2
    A[TH, [Q, R, PHI]] = [cph, -sph, -sph * q - cph * r]
    A[PSI, [Q, R]] = [sph / cth, cph / cth]
    A[PSI, PHI] = (cph * q - sph * r) / cth
    A[PSI, TH] = (sph * q + cph * r) * sth / cth**2

    A[OM, OM] = np.diag(dwd_dw)
    B[OM, :] = np.eye(4) * dwd_du
    return A, B


def hover_model(params: QuadParams) -> tuple[np.ndarray, np.ndarray]:
    """(A, B) at hover: the model the LQR is designed on (section 4.2)."""
    return linearize(params, *hover_point(params))


def augment(A: np.ndarray, B: np.ndarray, kint) -> tuple[np.ndarray, np.ndarray]:
    """The 20-state model of eq 4.9: x17..x20 = k_i * integral(ref - output) for x, y, z, psi.

    In error coordinates (ref = 0) the integrators see -k_i times x, y, z, psi.
    """
    ag = np.zeros((20, 20))
    ag[:16, :16] = A
    for i, col in enumerate((0, 2, 4, 10)):
        ag[16 + i, col] = -kint[i]
    bg = np.zeros((20, 4))
    bg[:16] = B
    return ag, bg
