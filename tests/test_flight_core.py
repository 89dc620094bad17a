"""Flight core: model, linearisation, LQR, integration, ground (thesis chapters 3-4)."""
from __future__ import annotations

import math

import numpy as np
import pytest

from quadswarm.sitl import kernel
from quadswarm.sitl.experiments import linear_closed_loop, nonlinear_step, open_loop_sinusoid, step_metrics
from quadswarm.sitl.linearize import augment, hover_model, hover_point, linearize
from quadswarm.sitl.lqr import LqrWeights, design, gain_for
from quadswarm.sitl.airframe import LINEAR_TILT_LIMIT, ROTOR_DC_MOTOR, QuadParams
from quadswarm.sitl.vehicle import Vehicle

pytestmark = pytest.mark.fast  # pure functions: no processes, no sockets

IDENTIFIED = QuadParams()
DC_MOTOR = QuadParams(rotor_model=ROTOR_DC_MOTOR)


def f(params, s, u):
    return np.array(kernel.deriv(np.array(params.as_tuple()), tuple(s), *u, True))


def numerical_jacobian(params, s0, u0, h=1e-6):
    A = np.zeros((16, 16))
    B = np.zeros((16, 4))
    for i in range(16):
        e = np.zeros(16)
        e[i] = h * max(1.0, abs(s0[i]))
        A[:, i] = (f(params, s0 + e, u0) - f(params, s0 - e, u0)) / (2 * e[i])
    for j in range(4):
        e = np.zeros(4)
        e[j] = h
        B[:, j] = (f(params, s0, u0 + e) - f(params, s0, u0 - e)) / (2 * h)
    return A, B


def test_hover_speed_matches_thesis():
    assert IDENTIFIED.hover_omega == pytest.approx(664.32, abs=0.01)
    assert 4 * IDENTIFIED.thrust(IDENTIFIED.hover_omega) == pytest.approx(IDENTIFIED.mass * 9.81, rel=1e-12)
    # Eq 3.13 with table 3.1: the hover voltage fits a 3-cell pack.
    assert IDENTIFIED.hover_volts == pytest.approx(8.90, abs=0.01)


@pytest.mark.parametrize("params", [IDENTIFIED, DC_MOTOR], ids=["identified", "dc-motor"])
def test_hover_is_an_equilibrium(params):
    s0, u0 = hover_point(params, yaw=0.7)
    assert np.abs(f(params, s0, u0)).max() < 1e-9


def non_hover_point():
    s0 = np.array([1.0, 0.8, -2.0, -0.4, -3.0, 0.3, 0.15, 0.2, -0.1, -0.3, 0.9, 0.25,
                   640.0, 700.0, 655.0, 690.0])
    return s0, np.array([8.1, 9.4, 8.7, 9.9])


@pytest.mark.parametrize("params", [IDENTIFIED, DC_MOTOR], ids=["identified", "dc-motor"])
@pytest.mark.parametrize("where", ["hover", "non-hover"])
def test_analytic_jacobian_equals_numerical(params, where):
    s0, u0 = hover_point(params) if where == "hover" else non_hover_point()
    A, B = linearize(params, s0, u0)
    An, Bn = numerical_jacobian(params, s0, u0)
    scale = max(np.abs(An).max(), 1.0)
    assert np.abs(A - An).max() / scale < 1e-5
    assert np.abs(B - Bn).max() / max(np.abs(Bn).max(), 1.0) < 1e-5


def test_hover_model_reduces_to_the_thesis_form():
    A, B = hover_model(IDENTIFIED)
    g, tdot = 9.81, IDENTIFIED.thrust_slope(IDENTIFIED.hover_omega)
    assert A[1, 8] == pytest.approx(-g)          # du = -g dtheta
    assert A[3, 6] == pytest.approx(g)           # dv = g dphi
    assert A[5, 12:16] == pytest.approx([-tdot / 0.694] * 4)  # erratum 3: minus
    assert np.diag(A)[12:16] == pytest.approx([-16.7] * 4)    # erratum 1: all rotor poles stable
    assert B[12:16] == pytest.approx(885.6 * np.eye(4))


def test_closed_loop_poles_are_stable():
    gain = design(IDENTIFIED)
    ag, bg = augment(*hover_model(IDENTIFIED), LqrWeights().k_int)
    poles = np.linalg.eigvals(ag - bg @ gain.K)
    assert poles.real.max() < 0
    assert np.sort_complex(poles) == pytest.approx(np.sort_complex(gain.poles), rel=1e-6)


def test_shipped_gain_is_the_fresh_design():
    """The cached table must not drift from what control.lqr gives today."""
    assert gain_for(IDENTIFIED).K == pytest.approx(design(IDENTIFIED).K, rel=1e-6, abs=1e-9)


def test_linear_step_settles_within_five_seconds():
    run = linear_closed_loop(ref_ned=(3.0, 4.0, -5.0))
    for axis, target in (("x", 3.0), ("y", 4.0), ("z", -5.0)):
        settle, overshoot = step_metrics(run["t"], run[axis], target, band=0.02)
        assert settle < 5.0, axis
        assert overshoot <= 0.10, axis


def test_nonlinear_step_from_hover():
    run = nonlinear_step(climb_to=-3.0, step_at=5.0, step_ne=(1.0, 2.0), t_end=15.0)
    after = run["t"] > 5.0
    for axis, target in (("x", 1.0), ("y", 2.0)):
        settle, _ = step_metrics(run["t"][after], run[axis][after], target, band=0.02)
        assert settle < 5.0, axis
    assert np.abs(run["z"][after] + 3.0).max() < 0.2
    assert run["tilt"].max() < math.radians(25.0)
    volts = run["volts"]
    assert volts.min() >= 0.0 and volts.max() <= IDENTIFIED.battery_volts


def test_linear_and_nonlinear_open_loop_agree_below_12_degrees():
    run = open_loop_sinusoid(ratio=1e-3, t_end=15.0)
    nl, lin = run["nonlinear"], run["linear"]
    valid = (np.abs(nl[:, 6]) < LINEAR_TILT_LIMIT) & (np.abs(nl[:, 8]) < LINEAR_TILT_LIMIT)
    end = np.flatnonzero(~valid)[0]
    assert end > 100, "the angles should stay small for a while"
    # Thesis 3.1.3: rates within ~0.1 deg/s, velocities within 1 m/s. Measured here: 0.16 deg/s
    # and 0.43 m/s at the 12 deg edge (the gyroscopic and Coriolis terms the linear model drops).
    rate_err = np.degrees(np.abs(nl[:end, [7, 9, 11]] - lin[:end, [7, 9, 11]]).max())
    vel_err = np.abs(nl[:end, [1, 3, 5]] - lin[:end, [1, 3, 5]]).max()
    assert rate_err < 0.3
    assert vel_err < 1.0


def test_vehicle_on_the_ground_stays_there():
    v = Vehicle(IDENTIFIED, (2.0, -1.0, 0.0))
    v.advance(5.0)
    assert v.pos_ned == (2.0, -1.0, 0.0) and v.landed
    # Armed at idle with the target on the ground: the rotors spin but it does not hop.
    v.arm()
    v.set_reference((2.0, -1.0, 0.0))
    v.advance(5.0)
    assert v.landed and v.pos_ned[2] == 0.0
    assert min(v.omega) > 0.8 * IDENTIFIED.hover_omega


def test_lift_off_and_soft_landing():
    v = Vehicle(IDENTIFIED, (0.0, 0.0, 0.0))
    v.arm()
    v.set_reference((0.0, 0.0, -1.0))
    v.advance(6.0)
    assert not v.landed and v.pos_ned[2] == pytest.approx(-1.0, abs=0.05)
    # Descend at 0.5 m/s (ArduCopter's LAND_SPEED) by moving the reference down.
    v.set_reference(v.pos_ned, vel_ned=(0.0, 0.0, 0.5))
    touchdown_speed = None
    while not v.landed and v.t < 20.0:
        touchdown_speed = v.vel_ned[2]
        v.advance(0.01)
    assert v.landed and v.pos_ned[2] == 0.0
    assert touchdown_speed < 0.7
    v.advance(2.0)
    assert v.landed and v.pos_ned[2] == 0.0


def test_compiled_kernel_matches_pure_python():
    if not hasattr(kernel.run_steps, "py_func"):
        pytest.skip("numba not installed: only the pure-Python kernel exists")
    g = gain_for(IDENTIFIED)
    prm = IDENTIFIED.as_tuple()
    s = tuple(hover_point(IDENTIFIED)[0])
    args = (g.flat(), (1.0, 1.0, 1.0, 1.0), s, (0.0,) * 4,
            (1.0, 2.0, -3.0, 0.5, 0.0, 0.0, 0.3, 0.2, -0.1, 0.0, 1.5, -0.5, 0.2), 500, 0.002, True, False, 0.0, 5.0)
    fast = kernel.run_steps(np.array(prm), np.array(args[0]), *args[1:])
    slow = kernel.run_steps.py_func(prm, *args)
    assert np.array(fast[0]) == pytest.approx(np.array(slow[0]), rel=1e-9, abs=1e-9)
    assert fast[3] == slow[3]


def test_step_rejects_a_foreign_dt():
    with pytest.raises(ValueError):
        Vehicle().step(0.01)
