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

from .jit import jit as _jit

# Indices into the flat parameter tuple built by QuadParams.as_tuple().
(P_M, P_L, P_IX, P_IY, P_IZ, P_KD, P_BA, P_IG, P_RA, P_KT, P_KV, P_G,
 P_G0, P_G1, P_G2, P_G3, P_LAM, P_KS, P_VBAT, P_MODEL, P_WHOV, P_UHOV) = range(22)

N_STATE = 16
N_INTEG = 4           # integral states x17..x20 of eq 4.9: x, y, z, psi
N_AUG = N_STATE + N_INTEG
LIFTOFF_MARGIN = 1.02  # total thrust must exceed this many weights to leave the ground (no chatter)
# The integral states learn only while the reference is at rest and the error is inside these
# bands. With the small integral weight the integrator mode is slow (pole -0.006/s): whatever a
# climb or a move (the lag behind a moving reference) wound into it would offset the hover for
# minutes. Steady-state errors at rest are what it is for, and they are small.
INTEG_BAND_M = 0.2
INTEG_BAND_RAD = 0.1
INTEG_REST_SPEED = 0.05  # m/s, |vx| + |vy| + |vz| of the reference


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
    ``ref`` = (x, y, z, vx, vy, vz, psi, ax, ay, az, jx, jy, jz) in NED (the jerk only moves the
    reference, in run_steps). Errors, velocities, feed-forwards
    and the x/y integrals are taken in the heading frame (level, turned by psi), because the
    hover model the gain was designed on has psi = 0 and x-dot = u.

    The reference acceleration is fed forward as the steady state that carries it: the tilt
    that points the thrust (du = -g dtheta, dv = g dphi on the hover model, exact here via atan),
    and the collective rotor speed and voltage for the thrust magnitude m |a - g| (the LQR
    alone would let the altitude sag by the thrust lost to tilt); the reference jerk as the roll
    and pitch rates that turn that tilt, so a tilt that ramps is flown, not trailed.
    """
    psi = s[10]
    cps, sps = math.cos(psi), math.sin(psi)
    ex, ey = s[0] - ref[0], s[2] - ref[1]
    vfx = cps * ref[3] + sps * ref[4]
    vfy = -sps * ref[3] + cps * ref[4]
    afx = cps * ref[7] + sps * ref[8]
    afy = -sps * ref[7] + cps * ref[8]
    g = prm[P_G]
    lift = g - ref[9]  # specific thrust needed along the vertical, m/s^2 (NED: az > 0 is down)
    th_ff = -math.atan2(afx, lift)
    rl = math.sqrt(lift * lift + afx * afx)
    ph_ff = math.atan2(afy, rl)
    # ... and the jerk as the rates that turn that tilt (the time derivatives of th_ff and ph_ff)
    jfx = cps * ref[10] + sps * ref[11]
    jfy = -sps * ref[10] + cps * ref[11]
    thd_ff = -(jfx * lift + afx * ref[12]) / (rl * rl)
    rld = (afx * jfx - lift * ref[12]) / rl
    phd_ff = (jfy * rl - afy * rld) / (afy * afy + rl * rl)
    p_ff = phd_ff
    q_ff = math.cos(ph_ff) * thd_ff
    whov = prm[P_WHOV]
    slope = prm[P_G1] + whov * (2.0 * prm[P_G2] + 3.0 * prm[P_G3] * whov)
    thrust_ff = 0.25 * prm[P_M] * (math.sqrt(afx * afx + afy * afy + lift * lift) - g)
    dw_ff = thrust_ff / slope
    w_ff = whov + dw_ff
    # Velocity in the heading frame (level, turned by psi): the body velocity's own w would read
    # a level flight at speed v with pitch theta as a climb of v sin(theta).
    sph, cph = math.sin(s[6]), math.cos(s[6])
    sth, cth = math.sin(s[8]), math.cos(s[8])
    w1 = sph * s[3] + cph * s[5]
    vhx = cth * s[1] + sth * w1
    vhy = cph * s[3] - sph * s[5]
    vhz = -sth * s[1] + cth * w1
    e = (cps * ex + sps * ey, vhx - vfx, -sps * ex + cps * ey, vhy - vfy,
         s[4] - ref[2], vhz - ref[5], s[6] - ph_ff, s[7] - p_ff, s[8] - th_ff, s[9] - q_ff, _wrap(psi - ref[6]),
         s[11], s[12] - w_ff, s[13] - w_ff, s[14] - w_ff, s[15] - w_ff,
         cps * xi[0] + sps * xi[1], -sps * xi[0] + cps * xi[1], xi[2], xi[3])
    vmax = prm[P_VBAT]
    u0 = prm[P_UHOV] + dw_ff * prm[P_LAM] / prm[P_KS]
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
def _integrate(xi, gain_dt, err, band, xi_max):
    """One Euler step of an integral state, only while the error is inside band (anti-windup)."""
    if -band < err < band:
        xi += gain_dt * err
    return min(max(xi, -xi_max), xi_max)


@_jit
def run_steps(prm, gain, kint, s, xi, ref, n, dt, armed, landed, ground_z, xi_max):
    """Advance n physics steps of dt seconds: LQR at every step, RK4 with the input held.

    ``kint`` = (k1, k2, k3, k4) of eq 4.9. The reference moves along its velocity, acceleration
    and jerk feed-forward (ref[3:6], ref[7:10], ref[10:13]: the exact cubic of a constant jerk), so
    a jerk-limited reference is tracked smoothly inside one call. Ground
    contact at NED z = ground_z: a landed vehicle stays put (no sinking, no bouncing) until its
    thrust exceeds LIFTOFF_MARGIN weights; a descending one touches down and stops. Integrators
    freeze on the ground, learn only at rest inside INTEG_BAND_* and are clamped to +-xi_max (anti-windup).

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
            if armed and abs(ref[3]) + abs(ref[4]) + abs(ref[5]) < INTEG_REST_SPEED:
                xi = (_integrate(xi[0], dt * kint[0], ref[0] - s[0], INTEG_BAND_M, xi_max),
                      _integrate(xi[1], dt * kint[1], ref[1] - s[2], INTEG_BAND_M, xi_max),
                      _integrate(xi[2], dt * kint[2], ref[2] - s[4], INTEG_BAND_M, xi_max),
                      _integrate(xi[3], dt * kint[3], _wrap(ref[6] - s[10]), INTEG_BAND_RAD, xi_max))
            if s[4] >= ground_z:
                # Touchdown: the ground takes the vertical speed and levels the airframe.
                s = (s[0], 0.0, s[2], 0.0, ground_z, 0.0, 0.0, 0.0, 0.0, 0.0, s[10], 0.0,
                     s[12], s[13], s[14], s[15])
                landed = True
        h2 = 0.5 * dt * dt
        h3 = dt * h2 / 3.0
        ref = (ref[0] + dt * ref[3] + h2 * ref[7] + h3 * ref[10], ref[1] + dt * ref[4] + h2 * ref[8] + h3 * ref[11],
               ref[2] + dt * ref[5] + h2 * ref[9] + h3 * ref[12], ref[3] + dt * ref[7] + h2 * ref[10],
               ref[4] + dt * ref[8] + h2 * ref[11], ref[5] + dt * ref[9] + h2 * ref[12], ref[6],
               ref[7] + dt * ref[10], ref[8] + dt * ref[11], ref[9] + dt * ref[12], ref[10], ref[11], ref[12])
    return s, xi, ref, landed, volts
