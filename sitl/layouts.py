"""Start layouts: where a spawn's vehicles stand (N, E, D in the swarm frame, m), as `--layout` names them."""
from __future__ import annotations

import math

from quadswarm.cli import parse_triple

KINDS = ("line", "circle", "grid")


def layout_positions(layout: str, count: int, spacing: float, offset=(0.0, 0.0, 0.0)) -> list[tuple[float, float, float]]:
    """Start positions for count vehicles, in sysid order: a line (east), a circle or a grid `spacing` m
    apart, or the N,E[,D] lines of a file; each shifted by offset (m). Raises ValueError."""
    on, oe, od = offset
    return [(n + on, e + oe, d + od) for n, e, d in _positions(layout, count, spacing)]


def _positions(layout: str, count: int, spacing: float) -> list[tuple[float, float, float]]:
    if layout == "line":
        return [(0.0, k * spacing, 0.0) for k in range(count)]
    if layout == "circle":
        if count == 1:
            return [(0.0, 0.0, 0.0)]
        r = spacing / (2.0 * math.sin(math.pi / count))
        return [(r * math.cos(2 * math.pi * k / count), r * math.sin(2 * math.pi * k / count), 0.0)
                for k in range(count)]
    if layout == "grid":
        cols = math.ceil(math.sqrt(count))
        return [((k // cols) * spacing, (k % cols) * spacing, 0.0) for k in range(count)]
    try:
        with open(layout, encoding="utf-8") as f:
            lines = f.read().splitlines()
    except OSError as e:
        raise ValueError(f"--layout must be line, circle, grid or a readable file: {layout}: "
                         f"{e.strerror}") from None
    pos = []
    for i, line in enumerate(lines, 1):
        line = line.split("#", 1)[0].strip()
        if not line:
            continue
        parts = line.replace(",", " ").split()
        if len(parts) == 2:
            parts.append("0")
        if len(parts) != 3:
            raise ValueError(f"{layout}:{i}: expected N,E[,D]")
        pos.append(parse_triple(",".join(parts), f"{layout}:{i}"))
    if len(pos) < count:
        raise ValueError(f"{layout}: {len(pos)} positions for --count {count}")
    return pos[:count]
