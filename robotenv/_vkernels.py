"""Compiled step of a batch of worlds: one numba call advances and observes E worlds.

It loops over the worlds and calls :func:`robotenv._kernels.world_step`, the same function the
single env's kernel calls, on views of batched buffers: the physics, observation and reward are
written once, so a world of :class:`robotenv.vector.VectorRobotEnv` is bit for bit the single
env (``tests/env/test_vector.py`` checks it). Nothing is allocated per step (up to 15
obstacles).
"""

from __future__ import annotations

from numba import njit

from robotenv._numba import ensure_cache_dir

ensure_cache_dir(__file__)  # before the first @njit(cache=True)

from robotenv._kernels import obstacle_state_one, world_step  # noqa: E402

__all__ = ["vec_step_kernel"]


@njit(cache=True)
def vec_step_kernel(  # noqa: D417
    idx,
    do_step,
    pose,
    req,
    t,
    lead,
    look_t,
    moving,
    motion,
    obs_c,
    obs_v,
    obs_r,
    robot,
    weights,
    n_obs_slots,
    new,
    wheels,
    excess,
    vel,
    obs,
    terms,
    scal,
    ref,
    trig,
    clr,
    order,
):
    """Advance (if ``do_step``) and observe the worlds ``idx``, writing their rows in place.

    Args:
        idx: ``(J,)`` int64 indices of the worlds to process; the other rows are left as they are.
        do_step: integrate one step (False at reset: only observe), for all of ``idx``.
        pose: ``(E, n, 3)`` poses before the step (may be the same array as ``new``: robot i's
            pose is read before its new pose is written, and the others are read from ``new``).
        req: ``(E, n, 2)`` requested wheel speeds.
        t: ``(E,)`` time of each world after the step [s].
        lead: ``(E, 7, n)`` leader rows per world (see ``env_step_kernel``).
        look_t, obs_r, robot, weights, n_obs_slots: as in ``env_step_kernel``.
        moving: the obstacles move: their state at ``t[k]`` is written into ``obs_c[k]``,
            ``obs_v[k]`` first (else those rows are used as they are: the t = 0 centres and
            zero velocities).
        motion: ``(kind, start, v, travel, path)`` of
            :func:`robotenv._kernels.obstacle_state_kernel`.
        obs_c, obs_v: ``(E, m, 2)`` obstacle centres and velocities per world.
        new, wheels, excess, vel, obs, terms, scal, ref, trig, clr, order: ``(E, ...)``
            outputs and scratch, one row per world, of the shapes
            :func:`robotenv._kernels.world_step` takes.
    """
    for j in range(idx.shape[0]):
        k = idx[j]
        if moving:
            obstacle_state_one(
                t[k], motion[0], motion[1], motion[2], motion[3], motion[4], obs_c[k], obs_v[k]
            )
        world_step(
            pose[k],
            req[k],
            do_step,
            t[k],
            lead[k],
            look_t,
            obs_c[k],
            obs_v[k],
            obs_r,
            robot,
            weights,
            n_obs_slots,
            new[k],
            wheels[k],
            excess[k],
            vel[k],
            obs[k],
            terms[k],
            scal[k],
            ref[k],
            trig[k],
            clr[k],
            order[k],
        )
