"""Formation shapes: follower offsets in the shape's body frame and its rotation.

Offsets are (n, 3) float64 arrays in metres in the shape body frame: x forward,
y right, z down (NED-aligned when the shape is not rotated). The leader sits at
the body origin and is not part of the offsets.
"""

from dataclasses import dataclass
from enum import StrEnum

import numpy as np

from ._arrays import count, points, positive
from .geometric import geometric_targets


def polygon_radius(d, n):
    """Circumradius of a regular n-gon with side `d` (thesis section 5.2).

    R = d / (2 sin(pi/n)), n = number of followers (errata 9).

    Parameters
    ----------
    d : float
        Side length, i.e. the spacing of adjacent followers, m.
    n : int
        Number of followers (vertices), >= 2.

    Returns
    -------
    float
        Radius, m. R = 1.5, n = 3 corresponds to d = 2.5981.
    """
    d = positive(d, "d")
    n = count(n)
    if n < 2:
        raise ValueError("polygon_radius needs n >= 2 followers (one follower has no side)")
    return d / (2.0 * np.sin(np.pi / n))


def polygon_offsets(n, radius):
    """Regular polygon around the leader, thesis eq 6.3.

    theta_i = i 2 pi / n for i = 1..n; offset_i = (R cos theta_i, R sin theta_i, 0).
    So the last follower sits straight ahead (+x body) and for n = 3 the first one
    is at 120 deg (right-rear in NED).

    Parameters
    ----------
    n : int
        Number of followers, >= 1.
    radius : float
        Circumradius R, m, > 0.

    Returns
    -------
    (n, 3) ndarray
        Offsets in the shape body frame, m.
    """
    n = count(n)
    radius = positive(radius, "radius")
    theta = np.arange(1, n + 1) * (2.0 * np.pi / n)
    return np.column_stack([radius * np.cos(theta), radius * np.sin(theta), np.zeros(n)])


def _alternating_ranks(n):
    # Followers 1, 2, 3, 4, ... get rank 1, 1, 2, 2, ... and side +1, -1, +1, -1,
    # so the shape stays symmetric about the leader for every n.
    k = np.arange(n)
    return (k // 2 + 1).astype(np.float64), np.where(k % 2 == 0, 1.0, -1.0)


def line_offsets(n, spacing):
    """Line abreast through the leader, along body y.

    Followers alternate right/left: y = +s, -s, +2s, -2s, ...

    Parameters
    ----------
    n : int
        Number of followers, >= 1.
    spacing : float
        Distance between neighbours on the line, m, > 0.

    Returns
    -------
    (n, 3) ndarray
        Offsets in the shape body frame, m.
    """
    n = count(n)
    spacing = positive(spacing, "spacing")
    rank, side = _alternating_ranks(n)
    return np.column_stack([np.zeros(n), side * rank * spacing, np.zeros(n)])


def wedge_offsets(n, spacing, angle_rad=np.pi / 6):
    """V (wedge) behind the leader, followers alternating right/left arm.

    Follower of rank k on an arm is k*spacing from the leader along a line at
    `angle_rad` from the body -x axis: (-k s cos a, +-k s sin a, 0).

    Parameters
    ----------
    n : int
        Number of followers, >= 1.
    spacing : float
        Distance between successive vehicles along an arm, m, > 0.
    angle_rad : float
        Half-angle of the V, rad, in (0, pi/2]; pi/2 degenerates to a line abreast.

    Returns
    -------
    (n, 3) ndarray
        Offsets in the shape body frame, m.
    """
    n = count(n)
    spacing = positive(spacing, "spacing")
    a = float(angle_rad)
    if not np.isfinite(a) or not 0.0 < a <= np.pi / 2:
        raise ValueError(f"wedge half-angle must be in (0, pi/2] rad, got {angle_rad!r}")
    rank, side = _alternating_ranks(n)
    return np.column_stack([-rank * spacing * np.cos(a), side * rank * spacing * np.sin(a), np.zeros(n)])


def grid_offsets(n, spacing):
    """Square grid whose front row holds the leader; followers fill it row by row backwards.

    The column count is the smallest odd number c with c*c - 1 >= n, so the leader's
    cell is the centre of the front row (x = 0) and is left out; later rows trail
    in -x body. Within a row, cells are taken centre-out, right before left.

    Parameters
    ----------
    n : int
        Number of followers, >= 1.
    spacing : float
        Grid pitch, m, > 0.

    Returns
    -------
    (n, 3) ndarray
        Offsets in the shape body frame, m.
    """
    n = count(n)
    spacing = positive(spacing, "spacing")
    cols = int(np.ceil(np.sqrt(n + 1)))
    cols += 1 - cols % 2
    half = cols // 2
    # centre-out column order: 0, +1, -1, +2, -2, ...
    col_order = [0] + [s * k for k in range(1, half + 1) for s in (1, -1)]
    cells = []
    row = 0
    while len(cells) < n:
        for c in col_order:
            if row == 0 and c == 0:
                continue
            cells.append((-row * spacing, c * spacing, 0.0))
            if len(cells) == n:
                break
        row += 1
    return np.array(cells, dtype=np.float64)


def offsets_from_file(path):
    """Read offsets from a text file: one "x y z" per line (commas or whitespace).

    Units m, shape body frame (NED-aligned). '#' starts a comment; blank lines are
    skipped.

    Returns
    -------
    (n, 3) ndarray

    Raises
    ------
    ValueError
        If the file is unreadable, empty, or a line is not three finite numbers.
    """
    try:
        with open(path, encoding="utf-8") as fh:
            lines = fh.readlines()
    except (OSError, UnicodeDecodeError) as exc:
        raise ValueError(f"cannot read offsets file {path}: {exc}") from None
    rows = []
    for lineno, raw in enumerate(lines, start=1):
        text = raw.split("#", 1)[0].replace(",", " ").split()
        if not text:
            continue
        if len(text) != 3:
            raise ValueError(f"{path}:{lineno}: expected 3 numbers 'x y z', got {len(text)}: {raw.strip()!r}")
        try:
            xyz = [float(t) for t in text]
        except ValueError:
            raise ValueError(f"{path}:{lineno}: not a number in {raw.strip()!r}") from None
        if not all(np.isfinite(xyz)):
            raise ValueError(f"{path}:{lineno}: non-finite value in {raw.strip()!r}")
        rows.append(xyz)
    if not rows:
        raise ValueError(f"{path}: no offsets found (expected lines 'x y z')")
    return np.array(rows, dtype=np.float64)


def _rx(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def _ry(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def _rz(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def shape_rotation(roll, pitch, yaw):
    """Body-to-NED rotation of the shape, section 6.2 (errata 4 fixed).

    The standard ZYX matrix R_nb = Rz(yaw) Ry(pitch) Rx(roll), with thesis names
    theta_x = roll, theta_y = pitch, theta_z = yaw; element (2,2) (1-based) is
    cos(theta_x) cos(theta_z), not the printed cos(theta_x) cos(psi).

    Parameters
    ----------
    roll, pitch, yaw : float
        Shape attitude angles, rad.

    Returns
    -------
    (3, 3) ndarray
        Orthonormal, det +1; v_ned = R @ v_body.
    """
    cx, sx = np.cos(roll), np.sin(roll)
    cy, sy = np.cos(pitch), np.sin(pitch)
    cz, sz = np.cos(yaw), np.sin(yaw)
    return np.array([
        [cy * cz, -cx * sz + sx * sy * cz, sx * sz + cx * sy * cz],
        [cy * sz, cx * cz + sx * sy * sz, -sx * cz + cx * sy * sz],
        [-sy, sx * cy, cx * cy],
    ])


@dataclass(frozen=True, eq=False)
class ShapeSpec:
    """A formation shape: body offsets plus the shape's attitude.

    Attributes
    ----------
    offsets_body : (n, 3) ndarray
        Follower offsets from the leader in the shape body frame, m (read-only copy).
    roll, pitch, yaw : float
        Shape attitude, rad (thesis theta_x, theta_y, theta_z).
    heading_locked : bool
        False: the shape is fixed in the NED frame. True: it turns with the leader's
        heading, total rotation Rz(leader_yaw) @ shape_rotation(roll, pitch, yaw).
    """

    offsets_body: np.ndarray
    roll: float = 0.0
    pitch: float = 0.0
    yaw: float = 0.0
    heading_locked: bool = False

    def __post_init__(self):
        off = points(self.offsets_body, "offsets_body").copy()
        off.setflags(write=False)
        object.__setattr__(self, "offsets_body", off)
        for name in ("roll", "pitch", "yaw"):
            v = float(getattr(self, name))
            if not np.isfinite(v):
                raise ValueError(f"{name} must be finite, got {v!r}")
            object.__setattr__(self, name, v)
        object.__setattr__(self, "heading_locked", bool(self.heading_locked))

    @property
    def n(self):
        """Number of followers."""
        return self.offsets_body.shape[0]

    def rotation(self, leader_yaw=0.0):
        """(3, 3) body-to-NED rotation in force for a leader heading `leader_yaw` (rad)."""
        r = shape_rotation(self.roll, self.pitch, self.yaw)
        return _rz(float(leader_yaw)) @ r if self.heading_locked else r

    def targets(self, leader_pos_ned, leader_yaw=0.0):
        """Follower target positions, NED m, shape (n, 3) (thesis eq 6.2).

        Parameters
        ----------
        leader_pos_ned : (3,) array_like
            Leader position, NED, m.
        leader_yaw : float
            Leader heading, rad; used only when heading_locked.
        """
        return geometric_targets(leader_pos_ned, self.offsets_body, self.rotation(leader_yaw))


class ShapeKind(StrEnum):
    """A named shape (make_shape); the values are the --shape spellings."""
    CIRCLE = "circle"
    POLYGON = "polygon"
    LINE = "line"
    WEDGE = "wedge"
    V = "v"             # the wedge by its other name
    GRID = "grid"

    @property
    def ring(self) -> bool:
        """Followers on a circle around the leader (the potential field's ring potential fits it)."""
        return self in (ShapeKind.CIRCLE, ShapeKind.POLYGON)

    @property
    def wedge(self) -> bool:
        """A V, whose half-angle is the keyword angle_rad."""
        return self in (ShapeKind.WEDGE, ShapeKind.V)


def make_shape(kind, n, size, **kw):
    """Offsets for a named shape; the CLI's entry point.

    Parameters
    ----------
    kind : ShapeKind or its value (any case)
        'circle' (size = radius R, m), 'polygon' (size = side d, m; radius from
        polygon_radius), 'line' (size = spacing, m), 'wedge' or 'v' (size = spacing
        along an arm, m; keyword angle_rad = V half-angle, rad, default pi/6),
        'grid' (size = pitch, m).
    n : int
        Number of followers, >= 1 (>= 2 for 'polygon').
    size : float
        Size in m as above, finite and > 0.

    Returns
    -------
    (n, 3) ndarray
        Offsets in the shape body frame, m.

    Raises
    ------
    ValueError
        Unknown kind, n < 1, size <= 0 or non-finite, or unexpected keywords.
    """
    if not isinstance(kind, str):
        raise ValueError(f"shape kind must be a string, got {kind!r}")
    try:
        k = ShapeKind(kind.strip().lower())
    except ValueError:
        raise ValueError(f"unknown shape {kind!r}; expected one of {', '.join(ShapeKind)}") from None
    n = count(n)
    size = positive(size, "shape size")
    allowed = {"angle_rad"} if k.wedge else set()
    extra = set(kw) - allowed
    if extra:
        raise ValueError(f"shape '{k}' takes no option(s) {', '.join(sorted(extra))}")
    if k is ShapeKind.CIRCLE:
        return polygon_offsets(n, size)
    if k is ShapeKind.POLYGON:
        return polygon_offsets(n, polygon_radius(size, n))
    if k is ShapeKind.LINE:
        return line_offsets(n, size)
    if k.wedge:
        return wedge_offsets(n, size, kw.get("angle_rad", np.pi / 6))
    return grid_offsets(n, size)


__all__ = [
    "polygon_radius", "polygon_offsets", "line_offsets", "wedge_offsets", "grid_offsets",
    "offsets_from_file", "shape_rotation", "ShapeSpec", "make_shape", "ShapeKind",
]
