"""quadswarm.formation: formation-control math on numpy arrays (no I/O).

Frames: NED, metres, radians. Shapes give follower offsets in the shape body frame;
the geometric method (thesis ch. 6) turns them into targets, the potential-field
method (ch. 5) generates follower paths from attraction to the leader and repulsion
between followers; avoidance (eqs 6.5-6.8) corrects either; assignment maps
followers to slots; metrics reproduce tables 6.1/6.2.
"""

from .assignment import assign_slots
from .avoidance import avoid, pair_repulsion, repulsion, repulsion_from
from .geometric import geometric_targets
from .metrics import leader_distances, pair_distance_table, pair_distances, settle_time
from .potential import (
    FieldMode,
    PotentialParams,
    attractive_force,
    attractive_potential,
    damping_force,
    field_mode,
    neighbour_pairs,
    potential_coordinates,
    potential_energy,
    potential_force,
    potential_step,
    potential_step_yaw,
    potential_velocity,
    repulsive_force,
    repulsive_potential,
    slot_potential_step,
    slot_potential_velocity,
)
from .shapes import (
    ShapeKind,
    ShapeSpec,
    grid_offsets,
    line_offsets,
    make_shape,
    offsets_from_file,
    polygon_offsets,
    polygon_radius,
    shape_rotation,
    wedge_offsets,
)

__all__ = [
    "assign_slots",
    "avoid", "pair_repulsion", "repulsion", "repulsion_from",
    "geometric_targets",
    "leader_distances", "pair_distance_table", "pair_distances", "settle_time",
    "FieldMode", "PotentialParams", "attractive_force", "attractive_potential", "damping_force",
    "field_mode",
    "neighbour_pairs", "potential_coordinates", "potential_energy", "potential_force",
    "potential_step", "potential_step_yaw", "potential_velocity", "repulsive_force",
    "repulsive_potential", "slot_potential_step", "slot_potential_velocity",
    "ShapeKind", "ShapeSpec", "grid_offsets", "line_offsets", "make_shape",
    "offsets_from_file", "polygon_offsets", "polygon_radius", "shape_rotation", "wedge_offsets",
]
