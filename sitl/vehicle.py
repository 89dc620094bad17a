"""One simulated quadrotor: nonlinear model + LQR autopilot + ground, advanced in sim time.

`Vehicle` is the unit the agent process runs. It knows nothing of modes or MAVLink: the
autopilot (sitl/autopilot.py) decides when to arm and where the reference goes, and reads
the state back through the properties below. All vectors are NED (z down), SI units.
"""
from __future__ import annotations

import math

import numpy as np

from . import kernel
from .lqr import LqrGain, LqrWeights, gain_for
from .airframe import QuadParams

PHYSICS_DT = 0.002  # s. RK4 is stable to |lambda dt| < 2.78; the fastest closed-loop pole is -18.2/s,
# so |lambda dt| = 0.036 leaves a 75x margin (and RK4 error ~ (lambda dt)^5 is negligible).
XI_MAX = 5.0        # clamp on each integral state (anti-windup), in k_i * m * s


class Vehicle:
    """A quadrotor standing on the ground at ``pos_ned`` (the ground height is pos_ned[2]).

    Parameters
    ----------
    params : QuadParams
        Physical table (thesis table 3.1).
    pos_ned : 3 floats, m
        Start position; the vehicle stands on the ground there, motors off, disarmed.
    yaw : float, rad
    gain : LqrGain, optional
        Defaults to the cached design for ``params`` and ``weights``.
    dt : float, s
        Physics (and controller) step.
    """

    def __init__(self, params: QuadParams = QuadParams(), pos_ned=(0.0, 0.0, 0.0), yaw: float = 0.0,
                 gain: LqrGain | None = None, weights: LqrWeights = LqrWeights(), dt: float = PHYSICS_DT):
        self.params = params
        self.gain = gain or gain_for(params, weights)
        self.dt = dt
        self.ground_z = float(pos_ned[2])
        self.t = 0.0
        self.armed = False
        self.landed = True
        self._steps = 0
        # The compiled kernel wants arrays; the pure-Python one is fastest on tuples.
        jit = hasattr(kernel.run_steps, "py_func")
        self._prm = np.array(params.as_tuple()) if jit else params.as_tuple()
        self._K = self.gain.K.ravel().copy() if jit else self.gain.flat()
        self._kint = tuple(float(k) for k in self.gain.k_int)
        s = [0.0] * kernel.N_STATE
        s[0], s[2], s[4], s[10] = float(pos_ned[0]), float(pos_ned[1]), self.ground_z, float(yaw)
        self._s = tuple(s)
        self._xi = (0.0, 0.0, 0.0, 0.0)
        self._ref = (s[0], s[2], s[4], 0.0, 0.0, 0.0, float(yaw), 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
        self._volts = (0.0, 0.0, 0.0, 0.0)

    # -- commands -------------------------------------------------------------------------
    def arm(self) -> None:
        """Power the motors. The integrators start from zero at each arming."""
        if not self.armed:
            self._xi = (0.0, 0.0, 0.0, 0.0)
        self.armed = True

    def disarm(self) -> None:
        self.armed = False

    def set_reference(self, pos_ned, vel_ned=(0.0, 0.0, 0.0), yaw: float = 0.0,
                      acc_ned=(0.0, 0.0, 0.0), jerk_ned=(0.0, 0.0, 0.0)) -> None:
        """Position target (m), velocity (m/s), acceleration (m/s^2) and jerk (m/s^3) feed-forward,
        heading (rad).

        All NED. Between calls the reference moves along ``vel_ned``, ``acc_ned`` and ``jerk_ned``
        (the exact cubic); the controller flies the tilt and thrust that the acceleration needs.
        """
        self._ref = (float(pos_ned[0]), float(pos_ned[1]), float(pos_ned[2]),
                     float(vel_ned[0]), float(vel_ned[1]), float(vel_ned[2]), float(yaw),
                     float(acc_ned[0]), float(acc_ned[1]), float(acc_ned[2]),
                     float(jerk_ned[0]), float(jerk_ned[1]), float(jerk_ned[2]))

    def advance(self, duration: float) -> None:
        """Integrate ``round(duration / dt)`` physics steps (at least one)."""
        self.step_n(max(1, int(round(duration / self.dt))))

    def step(self, dt: float | None = None) -> None:
        """One physics step (``dt`` must equal the vehicle's step if given)."""
        if dt is not None and abs(dt - self.dt) > 1e-12:
            raise ValueError(f"Vehicle steps at a fixed {self.dt} s; use advance() for other durations")
        self.step_n(1)

    def start_clock(self, steps: int) -> None:
        """Begin sim time at a given physics step (the swarm clock's grid) instead of 0; before any step."""
        if self._steps:
            raise RuntimeError("the clock has already run")
        self._steps = steps
        self.t = steps * self.dt

    def step_n(self, n: int) -> None:
        self._s, self._xi, self._ref, self.landed, self._volts = kernel.run_steps(
            self._prm, self._K, self._kint, self._s, self._xi, self._ref, n, self.dt,
            self.armed, self.landed, self.ground_z, XI_MAX)
        self._steps += n
        self.t = self._steps * self.dt

    # -- read-outs ------------------------------------------------------------------------
    @property
    def state(self) -> tuple[float, ...]:
        """The 16-state in the thesis's order (see `sitl.kernel`)."""
        return tuple(float(x) for x in self._s)

    @property
    def pos_ned(self) -> tuple[float, float, float]:
        s = self._s
        return float(s[0]), float(s[2]), float(s[4])

    @property
    def vel_body(self) -> tuple[float, float, float]:
        s = self._s
        return float(s[1]), float(s[3]), float(s[5])

    @property
    def vel_ned(self) -> tuple[float, float, float]:
        if self.landed:
            return 0.0, 0.0, 0.0
        d = kernel.deriv(self._prm, self._s, *self._volts, self.armed)
        return float(d[0]), float(d[2]), float(d[4])

    @property
    def acc_ned(self) -> tuple[float, float, float]:
        """NED acceleration (m/s^2): gravity plus the rotors' thrust along the body z axis (the model has no drag)."""
        if self.landed:
            return 0.0, 0.0, 0.0
        s, p = self._s, self.params
        f = sum(max(0.0, p.thrust(w)) for w in s[12:16]) / p.mass
        sph, cph, sth, cth = math.sin(s[6]), math.cos(s[6]), math.sin(s[8]), math.cos(s[8])
        sps, cps = math.sin(s[10]), math.cos(s[10])
        # R_nb times (0, 0, -f): the third column of eq 3.1
        return (-f * (sph * sps + cph * sth * cps), -f * (-sph * cps + cph * sth * sps), p.gravity - f * cph * cth)

    @property
    def euler(self) -> tuple[float, float, float]:
        """(roll, pitch, yaw), rad."""
        s = self._s
        return float(s[6]), float(s[8]), float(s[10])

    @property
    def rates_body(self) -> tuple[float, float, float]:
        s = self._s
        return float(s[7]), float(s[9]), float(s[11])

    @property
    def omega(self) -> tuple[float, float, float, float]:
        return tuple(float(x) for x in self._s[12:16])

    @property
    def volts(self) -> tuple[float, float, float, float]:
        return tuple(float(x) for x in self._volts)

    @property
    def reference(self) -> tuple[float, ...]:
        """(x, y, z, vx, vy, vz, yaw, ax, ay, az, jx, jy, jz) the controller tracks now (NED, m, m/s, rad,
        m/s^2, m/s^3)."""
        return tuple(float(x) for x in self._ref)

    @property
    def tilt(self) -> float:
        """Angle between the body z axis and the vertical, rad."""
        s = self._s
        return math.acos(max(-1.0, min(1.0, math.cos(s[6]) * math.cos(s[8]))))

    @property
    def power_w(self) -> float:
        """Electric power the four motors draw (W), from the DC-motor equation."""
        p = self.params
        total = 0.0
        for u, w in zip(self._volts, self._s[12:16]):
            current = (u - p.k_speed * w) / p.r_armature
            total += u * max(0.0, current)
        return total
