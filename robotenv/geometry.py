"""Clearances between robots and to obstacles, batched over leading axes."""

from __future__ import annotations

import numpy as np

__all__ = ["obstacle_clearance", "pairwise_distances"]


def pairwise_distances(xy: np.ndarray) -> np.ndarray:
    """Centre distances between robots, ``(..., n, 2)`` -> ``(..., n, n)``, inf on the diagonal."""
    d = xy[..., :, None, :] - xy[..., None, :, :]
    dist = np.sqrt(np.sum(d * d, axis=-1))
    n = xy.shape[-2]
    idx = np.arange(n)
    dist[..., idx, idx] = np.inf
    return dist


def obstacle_clearance(
    xy: np.ndarray, centres: np.ndarray, radii: np.ndarray, robot_radius: float
) -> np.ndarray:
    """Air gap between each robot body and each obstacle [m], negative when they overlap.

    Args:
        xy: ``(..., n, 2)`` robot centres.
        centres: ``(m, 2)`` obstacle centres, or ``(..., m, 2)`` (moving obstacles: the centres
            at the same leading indices as ``xy``).
        radii: ``(m,)`` obstacle radii.
        robot_radius: robot body radius.

    Returns:
        ``(..., n, m)`` clearances.
    """
    d = xy[..., :, None, :] - np.asarray(centres)[..., None, :, :]
    return np.sqrt(np.sum(d * d, axis=-1)) - radii - robot_radius
