"""Linear-MPC building blocks shared by the controller families.

- `augmented`: the incremental, integral-augmented model (3.8), (3.53) and its state layout;
- `condensed`: condensed prediction, cost and constraint rows (3.12), (3.30), (3.45);
- `qp`: the QP back-ends (DAQP default, OSQP) behind one `make_backend`;
- `riccati`: the Riccati terminal cost and LQR gain (3.14)-(3.17), cached;
- `terminal_set`: the terminal set Ω (3.27) of the terminal law.
"""

from controllers.linear.augmented import IncrementalLayout, incremental_model, integral_augmentation
from controllers.linear.condensed import (
    CondensedConstraints,
    ConstraintSpec,
    Prediction,
    condensed_constraints,
    condensed_cost,
    prediction_matrices,
)
from controllers.linear.qp import INFINITE_BOUND, DaqpBackend, OsqpBackend, QPResult, finite_bounds, make_backend
from controllers.linear.riccati import cached_riccati_terminal, riccati_terminal
from controllers.linear.terminal_set import terminal_constraint_set

__all__ = [
    "CondensedConstraints",
    "ConstraintSpec",
    "DaqpBackend",
    "INFINITE_BOUND",
    "IncrementalLayout",
    "OsqpBackend",
    "Prediction",
    "QPResult",
    "cached_riccati_terminal",
    "condensed_constraints",
    "condensed_cost",
    "finite_bounds",
    "incremental_model",
    "integral_augmentation",
    "make_backend",
    "prediction_matrices",
    "riccati_terminal",
    "terminal_constraint_set",
]
