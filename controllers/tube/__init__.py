"""The tube-based MPCs of sections 4.2 (RMPC) and 4.3 (REMPC): the outer-loop model (B.24)-(B.31),
(4.101)-(4.104), the tube design (LMI (4.36)-(4.37), K(ζ) (4.42), robust invariant Ω), and the
policies flown as the outer loop of the Appendix B cascade (`controllers.cascade`)."""

from controllers.tube.design import TubeDesign, TubeTuning, tube_design
from controllers.tube.outer_model import DiscreteOuterModel, OuterModel
from controllers.tube.outer_policy import FlightTube, OuterCommand, OuterPlan, OuterPolicy, OuterState, outer_reference
from controllers.tube.rempc import Rempc, RempcTuning
from controllers.tube.rmpc import Rmpc

__all__ = [
    "DiscreteOuterModel",
    "FlightTube",
    "OuterCommand",
    "OuterModel",
    "OuterPlan",
    "OuterPolicy",
    "OuterState",
    "Rempc",
    "RempcTuning",
    "Rmpc",
    "TubeDesign",
    "TubeTuning",
    "outer_reference",
    "tube_design",
]
