"""Generic, batched, fast optimizers: PSO, Coello's MOPSO and Pareto utilities.

They know nothing of robots: a problem is anything with ``n_dims``, ``lower``, ``upper``,
``n_objectives`` and a vectorised ``evaluate(X) -> F | (F, G)``; see :mod:`agents.optim.pso`,
:mod:`agents.optim.mopso` and :mod:`agents.optim.pareto` for the details.
"""

from agents.optim.mopso import (
    MOPSO,
    MOPSOOptions,
    MOPSOResult,
    minimize_mopso,
)
from agents.optim.pareto import (
    compromise,
    dominates,
    hypervolume,
    knee,
    lexicographic,
    nondominated_mask,
    normalize,
    stable_compromise,
    weighted,
)
from agents.optim.pso import (
    PSO,
    FunctionalProblem,
    Problem,
    PSOOptions,
    PSOResult,
    initial_swarm,
    minimize_pso,
)

__all__ = [
    "MOPSO",
    "PSO",
    "FunctionalProblem",
    "MOPSOOptions",
    "MOPSOResult",
    "PSOOptions",
    "PSOResult",
    "Problem",
    "compromise",
    "dominates",
    "hypervolume",
    "initial_swarm",
    "knee",
    "lexicographic",
    "minimize_mopso",
    "minimize_pso",
    "nondominated_mask",
    "normalize",
    "stable_compromise",
    "weighted",
]
