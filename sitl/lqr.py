"""The LQR autopilot gain: augmented 20-state hover design of eq 4.9 with `control.lqr`.

The thesis gives no Q, R or k_i. The weights below (LqrWeights) came from a grid search over
q_pos, q_vel, q_att, q_int and r against the criteria the thesis sets and the tests check: each
axis of the linear loop inside a 2 % band within 5 s with at most 10 % overshoot, and the
nonlinear vehicle flying a (1, 2) m step from a 3 m hover within 5 s, under 25 deg of tilt and
0.2 m of altitude loss. What mattered: a heavy roll/pitch weight (q_att) keeps the voltage off
its stops, where the linear design stops being true; velocity weight as large as position
weight damps the approach; a small integral weight, because LQR drives the integral state back
to zero and so overshoots in proportion to it. Measured with these defaults: linear step
(3, 4, -5) settles in 3.9 s with 1.5 % overshoot; the nonlinear (1, 2) step (with the kernel's
feed-forwards and integrator anti-windup) settles in 4.2 s with a 15 deg peak tilt and a 2.6 cm
altitude dip (ArduCopter SITL: 5.6 s, 15 deg).

The Riccati solve needs python-control (1.5 s and 135 MB to import). A vehicle must not pay
that, so gains are cached: `gain_for` first looks in the package's shipped table
(sitl/data/gains.json), then in the user's cache (~/.cache/quadswarm), and only then solves.
"""
from __future__ import annotations

import hashlib
import json
import os
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from .linearize import augment, hover_model
from .airframe import QuadParams

SHIPPED = Path(__file__).with_name("data") / "gains.json"


@dataclass(frozen=True)
class LqrWeights:
    """Diagonal LQR weights and the integrator constants k1..k4 of eq 4.9.

    q_pos (1/m^2): x and y error; q_alt (1/m^2): z error; q_yaw (1/rad^2): heading error;
    q_vel ((s/m)^2): body velocities; q_att (1/rad^2):
    roll and pitch; q_int: the four integral states; r_volt (1/V^2): each
    motor's voltage; k_int (1/s): the integrator constants k1..k4.
    """

    q_pos: float = 30.0
    q_alt: float = 90.0
    q_yaw: float = 10.0
    q_vel: float = 30.0
    q_att: float = 1000.0
    q_int: float = 0.003
    r_volt: float = 10.0
    k_int: tuple[float, float, float, float] = (1.0, 1.0, 1.0, 1.0)

    def matrices(self) -> tuple[np.ndarray, np.ndarray]:
        """(Q (20,20), R (4,4)) for the augmented state of `sitl.linearize.augment`."""
        q = np.zeros(20)
        q[[0, 2]] = self.q_pos
        q[4] = self.q_alt
        q[10] = self.q_yaw
        q[[1, 3, 5]] = self.q_vel
        q[[6, 8]] = self.q_att
        q[16:20] = self.q_int
        return np.diag(q), self.r_volt * np.eye(4)


@dataclass(frozen=True)
class LqrGain:
    """K (4, 20) in volts per augmented-state unit, and the closed-loop poles (1/s)."""

    K: np.ndarray
    poles: np.ndarray
    k_int: tuple[float, float, float, float]

    def flat(self) -> tuple[float, ...]:
        return tuple(float(x) for x in self.K.ravel())


def _key(params: QuadParams, weights: LqrWeights) -> str:
    text = json.dumps([params.as_tuple(), asdict(weights)], sort_keys=True)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def design(params: QuadParams, weights: LqrWeights = LqrWeights()) -> LqrGain:
    """Solve the Riccati equation (4.3) for the augmented hover model; returns K and poles."""
    import control  # deliberately late: only a design (not a flight) pays for this import

    ag, bg = augment(*hover_model(params), weights.k_int)
    q, r = weights.matrices()
    K, _, poles = control.lqr(ag, bg, q, r)
    return LqrGain(np.asarray(K), np.asarray(poles), weights.k_int)


def _user_cache() -> Path:
    return Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache")) / "quadswarm" / "gains.json"


def _load(path: Path) -> dict:
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError):
        return {}


def _entry(gain: LqrGain) -> dict:
    return {"K": gain.K.tolist(), "poles_re": gain.poles.real.tolist(),
            "poles_im": gain.poles.imag.tolist(), "k_int": list(gain.k_int)}


def gain_for(params: QuadParams, weights: LqrWeights = LqrWeights()) -> LqrGain:
    """The gain for this parameter set, from a cache when it has been designed before."""
    key = _key(params, weights)
    for path in (SHIPPED, _user_cache()):
        entry = _load(path).get(key)
        if entry:
            poles = np.array(entry["poles_re"]) + 1j * np.array(entry["poles_im"])
            return LqrGain(np.array(entry["K"]), poles, tuple(entry["k_int"]))
    gain = design(params, weights)
    cache = _user_cache()
    table = _load(cache)
    table[key] = _entry(gain)
    try:
        cache.parent.mkdir(parents=True, exist_ok=True)
        tmp = cache.with_suffix(f".{os.getpid()}.tmp")
        tmp.write_text(json.dumps(table))
        tmp.replace(cache)  # atomic: N agents designing at once never see half a file
    except OSError:
        pass  # a read-only home only costs the next process another solve
    return gain


def write_shipped(params: QuadParams = QuadParams(), weights: LqrWeights = LqrWeights()) -> None:
    """Regenerate the shipped table for the default vehicle (run after changing a default)."""
    SHIPPED.parent.mkdir(exist_ok=True)
    SHIPPED.write_text(json.dumps({_key(params, weights): _entry(design(params, weights))}, indent=1))


if __name__ == "__main__":
    write_shipped()
    print(f"wrote {SHIPPED}")
