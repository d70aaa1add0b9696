"""The economic MPC of section 4.1 (whole body, UAV perspective) and the potential fields (4.82)-(4.83)
it shares with the tube-based economic MPC of section 4.3."""

from controllers.economic.empc import Empc, EmpcLayout
from controllers.economic.potentials import (
    attractive_gradient,
    attractive_potential,
    distance_gradient,
    obstacle_switch,
    repulsive_gradient,
    repulsive_potential,
    signed_distance,
)
from controllers.economic.tuning import EmpcTuning

__all__ = [
    "Empc",
    "EmpcLayout",
    "EmpcTuning",
    "attractive_gradient",
    "attractive_potential",
    "distance_gradient",
    "obstacle_switch",
    "repulsive_gradient",
    "repulsive_potential",
    "signed_distance",
]
