"""The inner loop of Appendix B: the decoupled model (B.1)-(B.4), input-output feedback
linearisation (B.5)-(B.13), the mixed H2/H∞ gains (B.16)-(B.23) and the inner loop (B.14)."""

from controllers.inner.alone import InnerLoopAlone, inner_tuning_from
from controllers.inner.decoupled_model import DecoupledModel
from controllers.inner.h2hinf import MixedProblem, MixedSolution, solve_mixed
from controllers.inner.iofl import FeedbackLinearization
from controllers.inner.loop import InnerLoop, InnerTargets
from controllers.inner.tuning import InnerGains, InnerLoopTuning, inner_gains

__all__ = [
    "DecoupledModel",
    "FeedbackLinearization",
    "InnerGains",
    "InnerLoop",
    "InnerLoopAlone",
    "InnerLoopTuning",
    "InnerTargets",
    "MixedProblem",
    "MixedSolution",
    "inner_gains",
    "inner_tuning_from",
    "solve_mixed",
]
