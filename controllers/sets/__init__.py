"""Set arithmetic for the thesis's MPCs: boxes, zonotopes, H-polytopes, invariant sets, tubes.

- `Box`, `Zonotope`, `HPolytope`: the three set representations and their exact operations.
- `invariant`: terminal sets Ω, maximal (robust) positively invariant sets (3.27), (4.50).
- `tube`: reachable sets (4.43) and the tightened constraints (4.46), (4.47), (4.51) online.
- micro-benchmarks on thesis-shaped problems: `python -m benchmarks.sets` (repository root, not shipped).

Minkowski sums are done on zonotopes only; H-polytopes meet other sets through support
functions (Pontryagin differences), never through vertex enumeration beyond 2-D/3-D.
"""

from controllers.sets.box import Box
from controllers.sets.invariant import (
    InvariantSetResult,
    MinimalRPIResult,
    closed_loop_constraints,
    maximal_positively_invariant,
    maximal_robust_positively_invariant,
    maximal_robust_positively_invariant_polytopic,
    minimal_rpi_outer,
    polytopic_rpi_by_mismatch_bound,
)
from controllers.sets.polytope import EmptySetError, HPolytope, UnboundedSetError
from controllers.sets.tube import (
    TightenedConstraints,
    reachable_sets,
    tightened_bounds,
    tightened_terminal,
)
from controllers.sets.zonotope import Zonotope

__all__ = [
    "Box",
    "EmptySetError",
    "HPolytope",
    "InvariantSetResult",
    "MinimalRPIResult",
    "TightenedConstraints",
    "UnboundedSetError",
    "Zonotope",
    "closed_loop_constraints",
    "maximal_positively_invariant",
    "maximal_robust_positively_invariant",
    "maximal_robust_positively_invariant_polytopic",
    "minimal_rpi_outer",
    "polytopic_rpi_by_mismatch_bound",
    "reachable_sets",
    "tightened_bounds",
    "tightened_terminal",
]
