"""Compiled step of a batch of worlds: one numba call advances and observes E worlds.

It loops over the worlds and calls :func:`robotenv._kernels.world_step`, the same function the
single env's kernel calls, on row k of batched buffers: the physics, observation and reward are
written once, so a world of :class:`robotenv.vector.VectorRobotEnv` is bit for bit the single
env (``tests/env/test_vector.py`` checks it). Two things are computed once for a run of
consecutive worlds that share their inputs bit for bit (a deterministic function of the same
bits gives the same bits): the leader terms (:func:`robotenv._kernels.leader_terms`, ten of a
robot's fifteen sin/cos, shared by worlds at the same time with the same phases) and the
obstacle states of moving obstacles (shared by worlds at the same time). Nothing is allocated
per world (up to 15 obstacles).
"""

from __future__ import annotations

from numba import njit

from robotenv._numba import ensure_cache_dir

ensure_cache_dir(__file__)  # before the first @njit(cache=True)

from robotenv._kernels import batch_step  # noqa: E402

__all__ = ["vec_step_kernel"]


@njit(cache=True)
def vec_step_kernel(  # noqa: D417
    idx,
    do_step,
    req,
    t,
    t_bits,
    lead,
    lead_bits,
    look_t,
    moving,
    motion,
    obs_c0,
    obs_v0,
    obs_r,
    robot,
    weights,
    n_obs_slots,
    pose,
    wheels,
    obs,
    rew,
    pose_out,
    ref,
    wheels_out,
    excess,
    terms,
    scal,
    hits,
    contact,
):
    """Advance (if ``do_step``) and observe the worlds ``idx``, writing their rows in place.

    Args:
        idx: ``(J,)`` int64 indices of the worlds to process; the other rows are left as they are.
        do_step: integrate one step (False at reset: only observe), for all of ``idx``.
        req: ``(E, n, 2)`` requested wheel speeds.
        t: ``(E,)`` time of each world after the step [s]; ``t_bits`` the same array viewed as
            int64 (the bits compared to share the leader terms).
        lead: ``(E, 7, n)`` leader rows per world (see ``env_step_kernel``); ``lead_bits`` the
            same array viewed as int64.
        look_t, obs_r, robot, weights, n_obs_slots: as in ``env_step_kernel``.
        moving: the obstacles move: their state at ``t[k]`` is computed (else ``obs_c0``,
            ``obs_v0`` are used as they are: the t = 0 centres and zero velocities).
        motion: ``(kind, start, v, travel, path)`` of
            :func:`robotenv._kernels.obstacle_state_kernel`.
        obs_c0, obs_v0: ``(m, 2)`` the static obstacle centres and velocities.
        pose, wheels: ``(E, n, 3)`` and ``(E, n, 2)`` state, updated in place.
        obs, rew, pose_out, ref, wheels_out, excess, terms, scal, hits: outputs of
            :func:`robotenv._kernels.world_step` (leading world axis, or second for the
            channel-first ``excess``, ``terms``, ``scal``, ``hits``).
        contact: ``(E,)`` bool output, a robot of the world is in contact.
    """
    batch_step(
        idx,
        do_step,
        req,
        t,
        t_bits,
        lead,
        lead_bits,
        look_t,
        moving,
        motion,
        obs_c0,
        obs_v0,
        obs_r,
        robot,
        weights,
        n_obs_slots,
        pose,
        wheels,
        obs,
        rew,
        pose_out,
        ref,
        wheels_out,
        excess,
        terms,
        scal,
        hits,
        contact,
    )
