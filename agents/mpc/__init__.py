"""NMPC controllers of the paper: PSO-NMPC, WS-MOMPC and MOPSO-NMPC.

* :mod:`agents.mpc.problem` -- the NMPC problem (eqs. (5)/(7)): batched compiled rollout and
  cost over candidate plans, :class:`MPCWeights`, move blocking, warm start by shifting, and
  the coordination at encounters (``"priority"``: prioritized avoidance, the default of ``pso``
  and ``mopso``; ``"lanes"``: symmetric, the default of ``ws``; ``"right-hand"``: symmetric,
  as a penalty).
* :mod:`agents.mpc.swarm` -- :mod:`agents.optim` 's PSO and MOPSO applied to the problem,
  generic or fused into one compiled loop (bit-identical results).
* :mod:`agents.mpc.pso_nmpc`, :mod:`agents.mpc.ws_mompc`, :mod:`agents.mpc.mopso_nmpc` -- the
  controllers (``agents.make("pso" | "ws" | "mopso", scenario, **options)``).

Closed-loop runs and their measures are :func:`robotenv.evaluate.run_episode` and
:mod:`robotenv.metrics`, as for every other controller.
"""

from agents.mpc.mopso_nmpc import MOPSONMPC
from agents.mpc.problem import MPCWeights, NMPCProblem, make_blocks
from agents.mpc.pso_nmpc import PSONMPC
from agents.mpc.ws_mompc import WSMOMPC

__all__ = ["MOPSONMPC", "PSONMPC", "WSMOMPC", "MPCWeights", "NMPCProblem", "make_blocks"]
