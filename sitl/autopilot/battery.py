"""The battery: a 3S LiPo drained by the motors' electric power.

The motors see a fixed supply (the vehicle clips voltage at QuadParams.battery_volts), so the
battery is telemetry and a pre-arm check only: voltage, current, consumed mAh, remaining %.
The thesis's motor constants draw several hundred watts in hover, so a small pack empties in
minutes of sim time.
"""
from __future__ import annotations


class Battery:
    """Open-circuit 12.6 V full, 10.5 V empty, linear in the charge; a small internal resistance."""
    V_FULL, V_EMPTY, R_INTERNAL = 12.6, 10.5, 0.02

    def __init__(self, capacity_mah: float):
        self.capacity_mah = capacity_mah
        self.consumed_mah = 0.0
        self.energy_j = 0.0
        self.amps = 0.0
        self.volts = self.V_FULL

    @property
    def remaining(self) -> float:
        """State of charge, %."""
        return max(0.0, 100.0 * (1.0 - self.consumed_mah / max(self.capacity_mah, 1.0)))

    def update(self, power_w: float, dt: float) -> None:
        """Draw power_w (W) for dt sim seconds."""
        soc = self.remaining / 100.0
        v_oc = self.V_EMPTY + (self.V_FULL - self.V_EMPTY) * soc
        amps = power_w / max(v_oc, 1.0)
        self.amps = amps
        self.volts = v_oc - self.R_INTERNAL * amps
        self.consumed_mah += amps * dt / 3.6
        self.energy_j += power_w * dt
