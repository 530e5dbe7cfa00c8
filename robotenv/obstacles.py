"""Obstacle motion: centres and velocities of static and moving obstacles at any times.

The one definition of how obstacles move, used by the environment, the MPC predictions, the
metrics and the figures. An obstacle (:class:`robotenv.scenario.Obstacle`) is

* ``"static"``: at ``(x, y)`` for ever;
* ``"line"``: moving at ``(vx, vy)`` from ``(x, y)``; with ``travel = L > 0`` it goes back and
  forth (ping-pong) over ``L`` metres: the distance covered ``s = |v| t`` is folded by the
  triangle wave ``d(s) = L - |(s mod 2L) - L|``, so the centre is ``(x, y) + d(s) v / |v|`` and
  the velocity ``+v`` on the way out, ``-v`` on the way back (at the far end the velocity is
  already the returning one); ``travel = 0`` is unbounded straight motion;
* ``"lissajous"``: on its own curve ``path`` (the leader formula of :mod:`robotenv.leaders`),
  with the curve's analytic derivative as velocity.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from robotenv.leaders import LeaderParams, reference
from robotenv.scenario import Obstacle

__all__ = ["ObstacleMotion", "obstacle_states"]


class ObstacleMotion:
    """The motion parameters of ``m`` obstacles as arrays, for repeated batched evaluation.

    Build once (e.g. per environment) and call :meth:`states`; :func:`obstacle_states` is the
    one-shot form.
    """

    def __init__(self, obstacles: Sequence[Obstacle]):
        obstacles = tuple(obstacles)
        for k, o in enumerate(obstacles):
            if not isinstance(o, Obstacle):
                raise ValueError(f"obstacles[{k}] must be an Obstacle, got {o!r}")
        self.m = len(obstacles)
        """Number of obstacles."""
        self.start = np.array([[o.x, o.y] for o in obstacles], float).reshape(-1, 2)
        """``(m, 2)`` centres at t = 0 [m]."""
        self.radius = np.array([o.radius for o in obstacles], float)
        """``(m,)`` radii [m]."""
        self.static = all(o.is_static for o in obstacles)
        """True if no obstacle moves."""
        self._line = np.array([k for k, o in enumerate(obstacles) if o.motion == "line"], int)
        self._liss = np.array([k for k, o in enumerate(obstacles) if o.motion == "lissajous"], int)
        lines = [obstacles[k] for k in self._line]
        self._v = np.array([[o.vx, o.vy] for o in lines], float).reshape(-1, 2)
        self._speed = np.hypot(self._v[:, 0], self._v[:, 1])
        self._travel = np.array([o.travel for o in lines], float)
        self._paths = LeaderParams([obstacles[k].path for k in self._liss])
        # the same parameters per obstacle, for the compiled scalar-time twin (state_at)
        codes = {"static": 0, "line": 1, "lissajous": 2}
        self._kind = np.array([codes[o.motion] for o in obstacles], np.int64)
        self._vm = np.array([[o.vx, o.vy] for o in obstacles], float).reshape(-1, 2)
        self._travel_m = np.array([o.travel for o in obstacles], float)
        self._path_m = np.zeros((self.m, 7))
        for k in self._liss:
            pth = obstacles[k].path
            self._path_m[k] = [pth.w0, pth.phase, pth.ax, pth.ay, pth.ratio, pth.cx, pth.cy]

    def state_at(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`states` at one time, compiled (the env's per-step path): ``(m, 2)`` each."""
        from robotenv._kernels import obstacle_state_kernel

        return obstacle_state_kernel(
            float(t), self._kind, self.start, self._vm, self._travel_m, self._path_m
        )

    def states(self, times: np.ndarray | float) -> tuple[np.ndarray, np.ndarray]:
        """Centres and velocities at ``times`` (shape ``T``): ``pos, vel`` of shape ``T + (m, 2)``.

        Static obstacles are copied from their t = 0 centres exactly.
        """
        t = np.asarray(times, dtype=np.float64)
        pos = np.broadcast_to(self.start, t.shape + (self.m, 2)).copy()
        vel = np.zeros(t.shape + (self.m, 2))
        if len(self._line):
            tt = t[..., None]  # (..., n_line)
            s = self._speed * tt  # distance covered along the line
            bounded = self._travel > 0
            length = np.where(bounded, self._travel, 1.0)
            folded = np.mod(s, 2.0 * length)
            outward = folded < length
            d = np.where(bounded, np.where(outward, folded, 2.0 * length - folded), s)
            sign = np.where(bounded & ~outward, -1.0, 1.0)
            unit = self._v / self._speed[:, None]
            pos[..., self._line, :] = self.start[self._line] + d[..., None] * unit
            vel[..., self._line, :] = sign[..., None] * self._v
        if len(self._liss):
            p, v, _ = reference(self._paths, t[..., None])
            pos[..., self._liss, :] = p
            vel[..., self._liss, :] = v
        return pos, vel


def obstacle_states(
    obstacles: Sequence[Obstacle], times: np.ndarray | float
) -> tuple[np.ndarray, np.ndarray]:
    """Centres ``pos`` and velocities ``vel`` of every obstacle at every time.

    Args:
        obstacles: ``m`` obstacles.
        times: times [s], shape ``T`` (any shape; a scalar gives ``(m, 2)``).

    Returns:
        ``pos (T, m, 2)`` [m] and ``vel (T, m, 2)`` [m/s].
    """
    return ObstacleMotion(obstacles).states(times)
