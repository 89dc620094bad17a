"""The flight modes, one class per ArduCopter mode, by custom_mode number (`base.py`: the interface)."""
from __future__ import annotations

from .auto import Auto
from .base import Mode
from .brake import Brake
from .guided import Guided
from .land import Land
from .loiter import Loiter
from .rtl import Rtl

MODE_CLASSES: dict[int, type[Mode]] = {m.number: m for m in (Auto, Guided, Loiter, Rtl, Land, Brake)}
MODE_NUMBERS: dict[str, int] = {m.name: m.number for m in MODE_CLASSES.values()}

__all__ = ["MODE_CLASSES", "MODE_NUMBERS", "Mode", "Auto", "Brake", "Guided", "Land", "Loiter", "Rtl"]
