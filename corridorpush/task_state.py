"""Task-layer state: corridors, goals, observation, reward and cost buffers (Warp arrays).

Conventions (the deployment contract, see docs/task.md):

* Corridor vertices are env-local planar points ``(x, y)`` [m] in **counter-clockwise** order;
  edge ``i`` runs from vertex ``i`` to vertex ``(i + 1) % 4``.
* Signed edge distance ``d_i(p) = (p - v_i) . n_i`` with ``n_i`` the outward unit normal of edge
  ``i``: negative inside, positive outside, 0 on the edge. A point is inside the corridor iff
  ``max_i d_i(p) <= 0`` (points on an edge count as inside).
* Point order for per-point quantities is (robot base, box, local goal).
"""

from __future__ import annotations

from dataclasses import dataclass

import warp as wp


@dataclass
class TaskArrays:
    # ---- corridor sequence (set by training resampling or by Sim.set_task)
    seq_vertices: wp.array
    """(N, S, 4) vec2: corridor sequence, env-local, CCW [m]; S = SimConfig.max_corridors."""
    seq_goals: wp.array
    """(N, S) vec2: local goal of each corridor of the sequence [m]."""
    seq_len: wp.array
    """(N,) int32: corridors in use (>= 1)."""
    seq_index: wp.array
    """(N,) int32: the active corridor."""
    external: wp.array
    """(N,) int32: 1 where the task was set with Sim.set_task (no training resampling)."""
    # ---- active corridor and goals
    corridor: wp.array
    """(N, 4) vec2: the active corridor's vertices [m]."""
    local_goal: wp.array
    """(N,) vec2: the goal the policy sees (sub-goal / local goal) [m]."""
    final_goal: wp.array
    """(N,) vec2: the final goal [m]."""
    # ---- geometry, written every step
    edge_dist: wp.array
    """(N, 3, 4) float: signed distance of (robot, box, goal) to each edge [m]."""
    edge_normal: wp.array
    """(N, 4) vec2: outward unit normal of each edge, world frame."""
    robot_inside: wp.array
    """(N,) float: 1 if the robot base is inside the active corridor, else 0."""
    box_inside: wp.array
    """(N,) float: 1 if the box centre is inside the active corridor, else 0."""
    goal_reached: wp.array
    """(N,) int32: 1 on the step the box reached the local goal (within goal_tolerance)."""
    final_reached: wp.array
    """(N,) int32: 1 while the box is within goal_tolerance of the final goal."""
    # ---- spawn (written by sampling or set_task, read by the Sim's reset)
    spawn_robot: wp.array
    """(N,) vec3: robot spawn (x, y, yaw) env-local [m, m, rad]."""
    spawn_box: wp.array
    """(N,) vec2: box spawn (x, y) env-local [m]."""
    # ---- curriculum (device scalars so a captured graph sees changes)
    zeta: wp.array
    """(1,) float: curriculum zeta of alpha ~ U[0.5 - zeta, 1]."""
    margin_range: wp.array
    """(2,) float: corridor margin range [m]."""
    # ---- outputs
    actor_frame: wp.array
    """(N, 69) float: this step's actor frame (scaled, noised)."""
    actor_obs: wp.array
    """(N, H * 69) float: actor history, time-major, oldest first, newest last."""
    critic_obs: wp.array
    """(N, 69 + 69) float: privileged terms (Table II, config.CRITIC_TERMS order), then the
    actor's current frame without noise."""
    reward_terms: wp.array
    """(N, R) float: each reward term (unscaled, as the paper writes it), column per
    config.REWARD_NAMES."""
    reward: wp.array
    """(N,) float: sum_k scale_k * term_k * policy_dt."""
    cost_terms: wp.array
    """(N, K) float: each cost (scaled by Table VII), column per config.COST_NAMES."""
    terminated: wp.array
    """(N,) int32: fall / base contact / divergence this step."""
    time_out: wp.array
    """(N,) int32: episode length reached this step."""
    done: wp.array
    """(N,) int32: terminated or time_out."""
    diverged: wp.array
    """(N,) int32: physics diverged (NaN or absurd speed) this step."""
    episode_sums: wp.array
    """(N, R + K + 2) float: running episode sums of rewards, costs, then the r_1 share
    accumulator and steps outside the corridor, reset with the env."""


def allocate_task_arrays(num_envs: int, max_corridors: int, history: int, num_rewards: int,
                         num_costs: int, device) -> TaskArrays:
    """Zero-filled :class:`TaskArrays` (seq_len 1, zeta 0, margin 0)."""
    from .config import ACTOR_FRAME_DIM, CRITIC_PRIV_DIM

    n, s = int(num_envs), int(max_corridors)
    f32, i32 = wp.float32, wp.int32
    return TaskArrays(
        seq_vertices=wp.zeros((n, s, 4), dtype=wp.vec2, device=device),
        seq_goals=wp.zeros((n, s), dtype=wp.vec2, device=device),
        seq_len=wp.full(n, 1, dtype=i32, device=device),
        seq_index=wp.zeros(n, dtype=i32, device=device),
        external=wp.zeros(n, dtype=i32, device=device),
        corridor=wp.zeros((n, 4), dtype=wp.vec2, device=device),
        local_goal=wp.zeros(n, dtype=wp.vec2, device=device),
        final_goal=wp.zeros(n, dtype=wp.vec2, device=device),
        edge_dist=wp.zeros((n, 3, 4), dtype=f32, device=device),
        edge_normal=wp.zeros((n, 4), dtype=wp.vec2, device=device),
        robot_inside=wp.zeros(n, dtype=f32, device=device),
        box_inside=wp.zeros(n, dtype=f32, device=device),
        goal_reached=wp.zeros(n, dtype=i32, device=device),
        final_reached=wp.zeros(n, dtype=i32, device=device),
        spawn_robot=wp.zeros(n, dtype=wp.vec3, device=device),
        spawn_box=wp.zeros(n, dtype=wp.vec2, device=device),
        zeta=wp.zeros(1, dtype=f32, device=device),
        margin_range=wp.zeros(2, dtype=f32, device=device),
        actor_frame=wp.zeros((n, ACTOR_FRAME_DIM), dtype=f32, device=device),
        actor_obs=wp.zeros((n, history * ACTOR_FRAME_DIM), dtype=f32, device=device),
        critic_obs=wp.zeros((n, CRITIC_PRIV_DIM + ACTOR_FRAME_DIM), dtype=f32, device=device),
        reward_terms=wp.zeros((n, num_rewards), dtype=f32, device=device),
        reward=wp.zeros(n, dtype=f32, device=device),
        cost_terms=wp.zeros((n, num_costs), dtype=f32, device=device),
        terminated=wp.zeros(n, dtype=i32, device=device),
        time_out=wp.zeros(n, dtype=i32, device=device),
        done=wp.zeros(n, dtype=i32, device=device),
        diverged=wp.zeros(n, dtype=i32, device=device),
        episode_sums=wp.zeros((n, num_rewards + num_costs + 2), dtype=f32, device=device),
    )
