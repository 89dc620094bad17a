"""The hot loop: nonlinear quadrotor dynamics (eqs 3.2-3.4, 3.6, 3.12), the LQR law, RK4.

Written once in plain float arithmetic so the same source runs two ways: compiled by numba
when it is installed (about 1 µs a physics step), or as pure Python (about 20 µs a step) when
it is not, or when ``QUADSWARM_NO_JIT=1``. Small numpy arrays would cost ~170 µs a step here,
so nothing in this file allocates arrays: states are 16-tuples of floats.

State order (the thesis's, section 4.2), NED with z down, body velocities:
    0 x, 1 u, 2 y, 3 v, 4 z, 5 w, 6 phi, 7 p, 8 theta, 9 q, 10 psi, 11 r, 12..15 omega_1..4
Units: m, m/s, rad, rad/s; rotor speeds rad/s; motor voltages V.

Departures from the printed text (thesis-notes errata): rotor poles are all -lambda (erratum 1);
q-dot's cross term is (I_z - I_x)/I_y p r, as Euler's equations give (erratum 8); thrust is
clipped at zero, because the cubic fit of eq 3.6 is negative below ~37 rad/s.
"""
from __future__ import annotations

import math
import os

# Indices into the flat parameter tuple built by QuadParams.as_tuple().
(P_M, P_L, P_IX, P_IY, P_IZ, P_KD, P_BA, P_IG, P_RA, P_KT, P_KV, P_G,
 P_G0, P_G1, P_G2, P_G3, P_LAM, P_KS, P_VBAT, P_MODEL, P_WHOV, P_UHOV) = range(22)

N_STATE = 16
N_INTEG = 4           # integral states x17..x20 of eq 4.9: x, y, z, psi
N_AUG = N_STATE + N_INTEG
LIFTOFF_MARGIN = 1.02  # total thrust must exceed this many weights to leave the ground (no chatter)


def _jit(fn):
    if os.environ.get("QUADSWARM_NO_JIT") == "1":
        return fn
    try:
        import numba
    except ImportError:  # the pure-Python path is the same code, only slower
        return fn
    return numba.njit(cache=True, fastmath=False)(fn)


@_jit
def thrust(prm, w):
    """Thrust of one rotor (N) at speed w (rad/s), eq 3.6, never negative."""
    t = prm[P_G0] + w * (prm[P_G1] + w * (prm[P_G2] + w * prm[P_G3]))
    return t if t > 0.0 else 0.0


@_jit
def rotor_accel(prm, w, volts, armed):
    """d omega/dt (rad/s^2) of one rotor at speed w under motor voltage volts."""
    if not armed:
        return -prm[P_LAM] * w  # unpowered: the rotor spins down
    if prm[P_MODEL] == 0.0:
        return -prm[P_LAM] * (w - prm[P_WHOV]) + prm[P_KS] * (volts - prm[P_UHOV])
    drive = prm[P_KT] / prm[P_RA] * (volts - prm[P_KV] * w)
    return (drive - prm[P_KD] * w * w - prm[P_BA] * w) / prm[P_IG]


@_jit
def deriv(prm, s, u1, u2, u3, u4, armed):
    """Time derivative of the 16-state s under motor voltages u1..u4 (eqs 3.2-3.4)."""
    u, v, w = s[1], s[3], s[5]
    phi, p, th, q, psi, r = s[6], s[7], s[8], s[9], s[10], s[11]
    w1, w2, w3, w4 = s[12], s[13], s[14], s[15]
    m, arm, ix, iy, iz, ig = prm[P_M], prm[P_L], prm[P_IX], prm[P_IY], prm[P_IZ], prm[P_IG]
    kd, ba, g = prm[P_KD], prm[P_BA], prm[P_G]

    t1, t2, t3, t4 = thrust(prm, w1), thrust(prm, w2), thrust(prm, w3), thrust(prm, w4)
    a1 = rotor_accel(prm, w1, u1, armed)
    a2 = rotor_accel(prm, w2, u2, armed)
    a3 = rotor_accel(prm, w3, u3, armed)
    a4 = rotor_accel(prm, w4, u4, armed)
    w_r = -w1 + w2 - w3 + w4  # sum omega_j (-1)^j

    pd = arm / ix * (t2 - t4) + ig / ix * q * w_r + (iy - iz) / ix * q * r
    qd = arm / iy * (t3 - t1) - ig / iy * p * w_r + (iz - ix) / iy * p * r
    rd = (-(ig * a1 + kd * w1 * w1 + ba * w1) + (ig * a2 + kd * w2 * w2 + ba * w2)
          - (ig * a3 + kd * w3 * w3 + ba * w3) + (ig * a4 + kd * w4 * w4 + ba * w4)) / iz

    sph, cph = math.sin(phi), math.cos(phi)
    sth, cth = math.sin(th), math.cos(th)
    sps, cps = math.sin(psi), math.cos(psi)
    ud = v * r - w * q - g * sth
    vd = w * p - u * r + g * sph * cth
    wd = u * q - v * p + g * cph * cth - (t1 + t2 + t3 + t4) / m

    # Position in the inertial NED frame: R_nb (eq 3.1) times the body velocity.
    xd = cth * cps * u + (-cph * sps + sph * sth * cps) * v + (sph * sps + cph * sth * cps) * w
    yd = cth * sps * u + (cph * cps + sph * sth * sps) * v + (-sph * cps + cph * sth * sps) * w
    zd = -sth * u + sph * cth * v + cph * cth * w

    phid = p + (sph * q + cph * r) * sth / cth
    thd = cph * q - sph * r
    psid = (sph * q + cph * r) / cth
    return (xd, ud, yd, vd, zd, wd, phid, pd, thd, qd, psid, rd, a1, a2, a3, a4)


@_jit
def _axpy(s, k, h):
    return (s[0] + h * k[0], s[1] + h * k[1], s[2] + h * k[2], s[3] + h * k[3],
            s[4] + h * k[4], s[5] + h * k[5], s[6] + h * k[6], s[7] + h * k[7],
            s[8] + h * k[8], s[9] + h * k[9], s[10] + h * k[10], s[11] + h * k[11],
            s[12] + h * k[12], s[13] + h * k[13], s[14] + h * k[14], s[15] + h * k[15])


@_jit
def rk4(prm, s, u1, u2, u3, u4, armed, dt):
    """One fixed RK4 step of length dt (s) with the input held (zero-order hold)."""
    k1 = deriv(prm, s, u1, u2, u3, u4, armed)
    k2 = deriv(prm, _axpy(s, k1, 0.5 * dt), u1, u2, u3, u4, armed)
    k3 = deriv(prm, _axpy(s, k2, 0.5 * dt), u1, u2, u3, u4, armed)
    k4 = deriv(prm, _axpy(s, k3, dt), u1, u2, u3, u4, armed)
    h = dt / 6.0
    return (s[0] + h * (k1[0] + 2.0 * (k2[0] + k3[0]) + k4[0]),
            s[1] + h * (k1[1] + 2.0 * (k2[1] + k3[1]) + k4[1]),
            s[2] + h * (k1[2] + 2.0 * (k2[2] + k3[2]) + k4[2]),
            s[3] + h * (k1[3] + 2.0 * (k2[3] + k3[3]) + k4[3]),
            s[4] + h * (k1[4] + 2.0 * (k2[4] + k3[4]) + k4[4]),
            s[5] + h * (k1[5] + 2.0 * (k2[5] + k3[5]) + k4[5]),
            s[6] + h * (k1[6] + 2.0 * (k2[6] + k3[6]) + k4[6]),
            s[7] + h * (k1[7] + 2.0 * (k2[7] + k3[7]) + k4[7]),
            s[8] + h * (k1[8] + 2.0 * (k2[8] + k3[8]) + k4[8]),
            s[9] + h * (k1[9] + 2.0 * (k2[9] + k3[9]) + k4[9]),
            s[10] + h * (k1[10] + 2.0 * (k2[10] + k3[10]) + k4[10]),
            s[11] + h * (k1[11] + 2.0 * (k2[11] + k3[11]) + k4[11]),
            s[12] + h * (k1[12] + 2.0 * (k2[12] + k3[12]) + k4[12]),
            s[13] + h * (k1[13] + 2.0 * (k2[13] + k3[13]) + k4[13]),
            s[14] + h * (k1[14] + 2.0 * (k2[14] + k3[14]) + k4[14]),
            s[15] + h * (k1[15] + 2.0 * (k2[15] + k3[15]) + k4[15]))


@_jit
def _wrap(a):
    return (a + math.pi) % (2.0 * math.pi) - math.pi


@_jit
def lqr_volts(prm, gain, s, xi, ref):
    """The LQR law u = U0 - K e on the 20-state error, clipped to [0, battery] (V).

    ``gain`` is K (4 x 20) flattened row-major; ``xi`` the four integral states (NED x, y, z, psi);
    ``ref`` = (x, y, z, vx, vy, vz, psi) in NED. Horizontal errors, velocity feed-forward and the
    x/y integrals are turned into the heading frame, because the hover model the gain was
    designed on assumes psi = 0 (x-dot = u there).
    """
    psi = s[10]
    cps, sps = math.cos(psi), math.sin(psi)
    ex, ey = s[0] - ref[0], s[2] - ref[1]
    vfx = cps * ref[3] + sps * ref[4]
    vfy = -sps * ref[3] + cps * ref[4]
    whov = prm[P_WHOV]
    e = (cps * ex + sps * ey, s[1] - vfx, -sps * ex + cps * ey, s[3] - vfy,
         s[4] - ref[2], s[5] - ref[5], s[6], s[7], s[8], s[9], _wrap(psi - ref[6]), s[11],
         s[12] - whov, s[13] - whov, s[14] - whov, s[15] - whov,
         cps * xi[0] + sps * xi[1], -sps * xi[0] + cps * xi[1], xi[2], xi[3])
    vmax = prm[P_VBAT]
    u0 = prm[P_UHOV]
    out0 = u0
    out1 = u0
    out2 = u0
    out3 = u0
    for j in range(N_AUG):
        ej = e[j]
        out0 -= gain[j] * ej
        out1 -= gain[N_AUG + j] * ej
        out2 -= gain[2 * N_AUG + j] * ej
        out3 -= gain[3 * N_AUG + j] * ej
    return (min(max(out0, 0.0), vmax), min(max(out1, 0.0), vmax),
            min(max(out2, 0.0), vmax), min(max(out3, 0.0), vmax))


@_jit
def run_steps(prm, gain, kint, s, xi, ref, n, dt, armed, landed, ground_z, xi_max):
    """Advance n physics steps of dt seconds: LQR at every step, RK4 with the input held.

    ``kint`` = (k1, k2, k3, k4) of eq 4.9. The reference position moves along its velocity
    feed-forward (ref[3:6]) so a moving target is tracked smoothly inside one call. Ground
    contact at NED z = ground_z: a landed vehicle stays put (no sinking, no bouncing) until its
    thrust exceeds LIFTOFF_MARGIN weights; a descending one touches down and stops. Integrators
    freeze on the ground and are clamped to +-xi_max (anti-windup).

    Returns (s, xi, ref, landed, volts) after the last step.
    """
    volts = (0.0, 0.0, 0.0, 0.0)
    weight = prm[P_M] * prm[P_G]
    for _ in range(n):
        if armed:
            volts = lqr_volts(prm, gain, s, xi, ref)
        else:
            volts = (0.0, 0.0, 0.0, 0.0)
        if landed:
            # Only the rotors move; the ground holds the airframe.
            a1 = rotor_accel(prm, s[12], volts[0], armed)
            a2 = rotor_accel(prm, s[13], volts[1], armed)
            a3 = rotor_accel(prm, s[14], volts[2], armed)
            a4 = rotor_accel(prm, s[15], volts[3], armed)
            s = (s[0], 0.0, s[2], 0.0, ground_z, 0.0, 0.0, 0.0, 0.0, 0.0, s[10], 0.0,
                 max(0.0, s[12] + dt * a1), max(0.0, s[13] + dt * a2),
                 max(0.0, s[14] + dt * a3), max(0.0, s[15] + dt * a4))
            total = thrust(prm, s[12]) + thrust(prm, s[13]) + thrust(prm, s[14]) + thrust(prm, s[15])
            if armed and total > LIFTOFF_MARGIN * weight:
                landed = False
        else:
            s = rk4(prm, s, volts[0], volts[1], volts[2], volts[3], armed, dt)
            if armed:
                xi = (min(max(xi[0] + dt * kint[0] * (ref[0] - s[0]), -xi_max), xi_max),
                      min(max(xi[1] + dt * kint[1] * (ref[1] - s[2]), -xi_max), xi_max),
                      min(max(xi[2] + dt * kint[2] * (ref[2] - s[4]), -xi_max), xi_max),
                      min(max(xi[3] + dt * kint[3] * _wrap(ref[6] - s[10]), -xi_max), xi_max))
            if s[4] >= ground_z:
                # Touchdown: the ground takes the vertical speed and levels the airframe.
                s = (s[0], 0.0, s[2], 0.0, ground_z, 0.0, 0.0, 0.0, 0.0, 0.0, s[10], 0.0,
                     s[12], s[13], s[14], s[15])
                landed = True
        ref = (ref[0] + dt * ref[3], ref[1] + dt * ref[4], ref[2] + dt * ref[5],
               ref[3], ref[4], ref[5], ref[6])
    return s, xi, ref, landed, volts
