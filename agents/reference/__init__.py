"""Reference controllers the metaheuristic MPC agents are measured against.

``tracker`` (:class:`~agents.reference.tracker.KanayamaTracker`) is a classical kinematic
tracking law: cheap, with no obstacle or collision avoidance. The gradient-based NMPC agents
(``ipopt``, ``ipopt-central``) live in ``agents.reference.ipopt_nmpc``. Modules are imported
lazily by :func:`agents.make`, so nothing is imported here.
"""
