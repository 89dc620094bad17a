"""The experiments of chapters 3 and 4, as functions returning time series.

Used by `quadswarm figures` (the plots) and by the tests (the numbers). Each returns a dict of
numpy arrays keyed by name; time in s, positions NED in m, angles in rad.
"""
from __future__ import annotations

import math

import numpy as np
from scipy.linalg import expm

from . import kernel
from .linearize import augment, hover_model, hover_point
from .lqr import LqrWeights, gain_for
from .airframe import ROTOR_IDENTIFIED, QuadParams
from .vehicle import PHYSICS_DT, Vehicle


def _settle(t: np.ndarray, y: np.ndarray, target: float, band: float) -> float:
    """First time after which |y - target| stays within band * |target| (nan if never)."""
    outside = np.flatnonzero(np.abs(y - target) > band * abs(target))
    if len(outside) == 0:
        return float(t[0])
    if outside[-1] + 1 >= len(t):
        return math.nan
    return float(t[outside[-1] + 1])


def step_metrics(t: np.ndarray, y: np.ndarray, target: float, band: float = 0.02) -> tuple[float, float]:
    """(settling time into the band (s, from t[0]), overshoot as a fraction of the step)."""
    start = y[0]
    span = target - start
    overshoot = max(0.0, float(np.max((y - target) * np.sign(span))) / abs(span))
    return _settle(t, y, target, band) - float(t[0]), overshoot


def linear_closed_loop(params: QuadParams = QuadParams(), weights: LqrWeights = LqrWeights(),
                       ref_ned=(3.0, 4.0, -5.0), t_end: float = 10.0, dt: float = 0.005) -> dict:
    """Linear hover model under the LQR tracking a step from rest at the origin (figs 4.4-4.5)."""
    gain = gain_for(params, weights)
    ag, bg = augment(*hover_model(params), weights.k_int)
    step = expm((ag - bg @ gain.K) * dt)
    # Error coordinates: the state starts at minus the reference.
    e = np.zeros(20)
    e[[0, 2, 4]] = -np.asarray(ref_ned, float)
    t = np.arange(0.0, t_end + dt / 2, dt)
    hist = np.empty((len(t), 20))
    for i in range(len(t)):
        hist[i] = e
        e = step @ e
    volts = params.hover_volts - hist @ gain.K.T
    return {"t": t, "x": hist[:, 0] + ref_ned[0], "y": hist[:, 2] + ref_ned[1], "z": hist[:, 4] + ref_ned[2],
            "phi": hist[:, 6], "theta": hist[:, 8], "volts": volts}


def nonlinear_step(params: QuadParams = QuadParams(), weights: LqrWeights = LqrWeights(),
                   climb_to: float = -3.0, step_at: float = 5.0, step_ne=(1.0, 2.0),
                   t_end: float = 15.0, sample: float = 0.01) -> dict:
    """Figure 4.6: from the ground climb to z = climb_to, then at step_at step to step_ne."""
    v = Vehicle(params, (0.0, 0.0, 0.0), weights=weights)
    v.arm()
    v.set_reference((0.0, 0.0, climb_to))
    rows = []
    while v.t < t_end - 1e-9:
        if step_at <= v.t < step_at + sample / 2:
            v.set_reference((step_ne[0], step_ne[1], climb_to))
        v.advance(sample)
        rows.append((v.t, *v.pos_ned, *v.euler, v.tilt, *v.volts))
    a = np.array(rows)
    keys = ("t", "x", "y", "z", "phi", "theta", "psi", "tilt")
    out = {k: a[:, i] for i, k in enumerate(keys)}
    out["volts"] = a[:, 8:12]
    return out


def open_loop_sinusoid(params: QuadParams = QuadParams(), ratio: float = 1e-3, t_end: float = 15.0,
                       dt: float = PHYSICS_DT) -> dict:
    """Eq 3.14: rotor speeds 1 and 2 swing by +-ratio*omega_hov, sin(2 pi t / 15); 3 and 4 hold.

    The nonlinear model is driven by the voltages that make its rotors follow eq 3.14 exactly
    (the inverse of the identified rotor model); the linear hover model gets the same voltage
    deviations. Both start in hover at the origin. Returns both state histories (k, 16).
    """
    if params.rotor_model != ROTOR_IDENTIFIED:
        raise ValueError("the open-loop comparison inverts the identified rotor model (eq 3.12)")
    s0, u0 = hover_point(params)
    A, B = hover_model(params)
    prm = np.array(params.as_tuple())
    w_h, lam, ks = params.hover_omega, params.rotor_lambda, params.rotor_gain

    def volts(t: float) -> np.ndarray:
        phase = 2.0 * math.pi * t / 15.0
        dw = ratio * w_h * math.sin(phase)
        dw_dot = ratio * w_h * 2.0 * math.pi / 15.0 * math.cos(phase)
        sign = np.array([-1.0, 1.0, 0.0, 0.0])
        # dw_dot = -lam dw + ks dU  =>  dU = (dw_dot + lam dw) / ks
        return u0 + sign * (dw_dot + lam * dw) / ks

    # Eq 3.14 starts at hover with d omega/dt != 0; the rotors must start on the prescribed path.
    t = np.arange(0.0, t_end + dt / 2, dt)
    nl = np.empty((len(t), 16))
    lin = np.empty((len(t), 16))
    s = tuple(s0)
    x = np.zeros(16)
    step_lin = expm(np.block([[A, B], [np.zeros((4, 20))]]) * dt)  # exact ZOH discretisation
    for i, ti in enumerate(t):
        nl[i] = s
        lin[i] = x + s0
        u = volts(ti + dt / 2)  # midpoint hold: second-order accurate for both models
        s = kernel.rk4(prm, s, u[0], u[1], u[2], u[3], True, dt)
        x = (step_lin @ np.concatenate([x, u - u0]))[:16]
    return {"t": t, "nonlinear": nl, "linear": lin}
