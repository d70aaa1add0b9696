"""The chapter 3 tracking MPCs: LTI-MPC (3.1) and LTV-MPC (3.2) in the load perspective, and their tuning."""

from controllers.tracking.mpc import Chapter3Mpc, LtiMpc, LtvMpc
from controllers.tracking.tuning import Chapter3Tuning

__all__ = ["Chapter3Mpc", "Chapter3Tuning", "LtiMpc", "LtvMpc"]
