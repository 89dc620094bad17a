"""The airframe: table 3.1 of the thesis, the identified thrust and rotor models, the battery voltage.

One frozen table of physical constants with units, kept apart from the dynamics (as RotorPy keeps
`*_params.py` apart from `multirotor.py`). Not to be confused with the autopilot's MAVLink parameter
table (`sitl.autopilot.params`), which a ground station reads and sets. Everything derived from
this one (hover speed, hover voltage, thrust slope) is a function of the table, never a second
copy of a number.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

ROTOR_IDENTIFIED = 0  # eq 3.12: first-order fit about hover, dw/dt = -lambda (w - w_hov) + K (U - U0)
ROTOR_DC_MOTOR = 1    # I_G dw/dt = (k_t/R_a)(U - k_v w) - k_D w^2 - B_a w  (armature inductance neglected)


@dataclass(frozen=True)
class QuadParams:
    """Physical parameters of one quadrotor (thesis table 3.1, eqs 3.6, 3.12, 3.13). SI units."""

    mass: float = 0.694            # kg, total mass m
    arm: float = 0.18              # m, lever length L of each arm
    ixx: float = 5.87e-3           # kg m^2
    iyy: float = 5.87e-3           # kg m^2
    izz: float = 10.73e-3          # kg m^2
    k_drag: float = 1.18e-7        # N m s^2, rotor air-drag torque coefficient k_D
    b_friction: float = 1.23e-6    # N m s, linear friction torque coefficient B_a
    i_rotor: float = 1.5e-5        # kg m^2, rotor inertia I_G
    r_armature: float = 0.26       # ohm, R_a
    k_torque: float = 3.7e-3       # N m / A, k_t
    k_speed: float = 7.8e-3        # V s, k_v (back-EMF)
    l_armature: float = 1.9e-3     # H, L_a (documented; its pole is far faster than the rotor's and is neglected)
    gravity: float = 9.81          # m/s^2
    # Thrust per rotor, eq 3.6: T(w) = sum_i gamma_i w^i  (N, w in rad/s).
    thrust_coeffs: tuple[float, float, float, float] = (-47.7e-3, 1.3e-3, -1.44e-6, 5.19e-9)
    rotor_lambda: float = 16.7     # 1/s, identified rotor pole lambda_s (eq 3.12)
    rotor_gain: float = 885.6      # rad/s^2 per V, identified K_s (eq 3.12)
    battery_volts: float = 11.1    # V, 3-cell pack: the motor voltage is clipped to [0, battery_volts]
    rotor_model: int = ROTOR_IDENTIFIED

    def thrust(self, omega: float) -> float:
        """Thrust of one rotor at speed ``omega`` (rad/s), N, eq 3.6 (never negative)."""
        g0, g1, g2, g3 = self.thrust_coeffs
        return max(0.0, g0 + omega * (g1 + omega * (g2 + omega * g3)))

    def thrust_slope(self, omega: float) -> float:
        """dT/domega at ``omega`` (N s/rad), eq 3.7."""
        _, g1, g2, g3 = self.thrust_coeffs
        return g1 + 2.0 * g2 * omega + 3.0 * g3 * omega * omega

    @property
    def hover_omega(self) -> float:
        """Rotor speed at which 4 T(w) = m g (rad/s); thesis: 664.3250."""
        target = self.mass * self.gravity / 4.0
        w = 600.0
        for _ in range(50):  # Newton on a monotone cubic: converges in a handful of steps
            step = (self.thrust(w) - target) / self.thrust_slope(w)
            w -= step
            if abs(step) < 1e-12:
                break
        return w

    @property
    def hover_volts(self) -> float:
        """Motor voltage that holds the hover speed in steady state, eq 3.13 (V)."""
        w = self.hover_omega
        return (self.k_drag * self.r_armature / self.k_torque) * w * w + (
            (self.b_friction * self.r_armature + self.k_speed * self.k_torque) / self.k_torque
        ) * w

    def as_tuple(self) -> tuple[float, ...]:
        """Flat numeric table the JIT kernel reads (order fixed by `sitl.kernel.P_*`)."""
        g0, g1, g2, g3 = self.thrust_coeffs
        return (
            self.mass, self.arm, self.ixx, self.iyy, self.izz, self.k_drag, self.b_friction,
            self.i_rotor, self.r_armature, self.k_torque, self.k_speed, self.gravity,
            g0, g1, g2, g3, self.rotor_lambda, self.rotor_gain, self.battery_volts,
            float(self.rotor_model), self.hover_omega, self.hover_volts,
        )


DEFAULT = QuadParams()

# Section 3.1.3: the linear model is trusted while |roll|, |pitch| stay under this (rad).
LINEAR_TILT_LIMIT = math.radians(12.0)
