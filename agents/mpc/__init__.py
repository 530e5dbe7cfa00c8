"""NMPC controllers of the paper: PSO-NMPC, WS-MOMPC and MOPSO-NMPC.

* :mod:`agents.mpc.problem` -- the NMPC problem (eqs. (5)/(7)): batched compiled rollout and
  cost over candidate plans, :class:`MPCWeights`, move blocking, warm start by shifting, and
  the coordination at encounters (``"priority"``: prioritized avoidance, the default of ``pso``
  and ``mopso``; ``"lanes"``: symmetric, the default of ``ws``; ``"right-hand"``: symmetric,
  as a penalty; ``"symmetric"``: plain mutual avoidance, the ``paper`` variants).
* :mod:`agents.mpc.swarm` -- :mod:`agents.optim` 's PSO and MOPSO applied to the problem,
  generic or fused into one compiled loop (bit-identical results).
* :mod:`agents.mpc.pso_nmpc`, :mod:`agents.mpc.ws_mompc`, :mod:`agents.mpc.mopso_nmpc` -- the
  controllers (``agents.make("pso" | "ws" | "mopso", scenario, **options)``).

Each controller has a ``paper`` variant (``agents.make("mopso:paper", ...)``, classes
``PaperPSONMPC``, ``PaperMOPSONMPC``, ``PaperWSMOMPC``): the paper's formulation as far as its
text goes. ``docs/variants.md`` holds the table of the choices made where the paper is silent
and the table of the default controllers' departures from the paper with their measured reasons.

Closed-loop runs and their measures are :func:`harness.runner.run_episode` and
:mod:`robotenv.metrics`, as for every other controller.
"""

from agents.mpc.mopso_nmpc import MOPSONMPC, PaperMOPSONMPC
from agents.mpc.problem import PAPER_WEIGHTS, MPCWeights, NMPCProblem, make_blocks
from agents.mpc.pso_nmpc import PSONMPC, PaperPSONMPC
from agents.mpc.ws_mompc import WSMOMPC, PaperWSMOMPC

__all__ = ["MOPSONMPC", "PAPER_WEIGHTS", "PSONMPC", "WSMOMPC", "MPCWeights", "NMPCProblem",
           "PaperMOPSONMPC", "PaperPSONMPC", "PaperWSMOMPC", "make_blocks"]
