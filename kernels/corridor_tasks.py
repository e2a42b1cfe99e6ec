"""Training corridors, perpendicular-turn tasks and planner sequences on device (section III-B).

What a corridor *is* (vertex order, normals, signed distances, the inside test) and the
geometry built from robot, box and sub-goal live in :mod:`kernels.corridor`; this module decides
*which* corridor an env has: the first one of an episode (``reset_corridor``: drawn for training
envs, a perpendicular-turn task with probability ``corner_fraction``, a hand-off task with
probability ``handoff_fraction``, entry 0 of the sequence for external envs) and the next one
when the box reaches the local goal (``resample_corridor``).
Conventions and degenerate cases: docs/task.md.
"""

from __future__ import annotations

import warp as wp

from corridorpush.config import CorridorConfig

from . import task_sampling
from .corridor import (MIN_LENGTH, corridor_bounds, corridor_vertex, perp, push_direction, subgoal,
                       xy)


# ------------------------------------------------------------ training corridor and sequences
@wp.func
def rotate(d: wp.vec2, a: float) -> wp.vec2:
    """d turned counter-clockwise by a [rad]."""
    c = wp.cos(a)
    s = wp.sin(a)
    return wp.vec2(c * d[0] - s * d[1], s * d[0] + c * d[1])


@wp.func
def corridor_axis(d: wp.vec2, u_mix: float, u_angle: float, random_fraction: float) -> wp.vec2:
    """The corridor's frame axis: the push direction d, or (if u_mix < random_fraction) d turned
    by the angle 2 pi u_angle - pi (uniforms in [0, 1))."""
    if u_mix >= random_fraction:
        return d
    return rotate(d, 2.0 * wp.pi * u_angle - wp.pi)


@wp.func
def union_bounds(a: wp.vec4, b: wp.vec4) -> wp.vec4:
    """Smallest (u_lo, u_hi, v_lo, v_hi) holding both bounds (same origin and direction)."""
    return wp.vec4(wp.min(a[0], b[0]), wp.max(a[1], b[1]), wp.min(a[2], b[2]), wp.max(a[3], b[3]))


@wp.func
def box_half_extent(size: wp.vec3) -> float:
    """Half the larger planar edge of a box [m]."""
    return 0.5 * wp.max(size[0], size[1])


@wp.func
def walkround_bounds(b: wp.vec4, p_r: wp.vec2, p_obj: wp.vec2, d_push: wp.vec2, d: wp.vec2,
                     s: float, m: float) -> wp.vec4:
    """Bounds b (frame d about p_obj) grown by m around the two points a robot that is not yet
    behind the box passes on its way to push it along d_push: the pushing stance behind the box,
    p_obj - s d_push, and the pass beside it on the robot's side, p_obj + s n (n = +-perp(d_push)
    towards the robot, +perp(d_push) if it is on the line), s = box half + clearance [m]. A robot
    already behind the box (its position along d_push at or below -s) passes nothing: b."""
    if wp.dot(p_r - p_obj, d_push) <= -s:
        return b
    n = perp(d_push)
    if wp.dot(p_r - p_obj, n) < 0.0:
        n = -n
    return union_bounds(b, corridor_bounds(p_obj - s * d_push, p_obj, p_obj + s * n, d, m))


@wp.func
def store_training_corridor(env: int, u_alpha: float, u_margin: float, u_mix: float,
                            u_angle: float, u_clear: float, random_axis_fraction: float,
                            goal_tolerance: float, box_half: float, walkround_clearance: float,
                            walkround_clearance_min: float, p_r: wp.vec2,
                            p_obj: wp.vec2, p_goal: wp.vec2, zeta: float, margin_lo: float,
                            margin_hi: float, corridor_out: wp.array2d(dtype=wp.vec2),
                            local_goal_out: wp.array(dtype=wp.vec2),
                            seq_vertices_out: wp.array3d(dtype=wp.vec2),
                            seq_goals_out: wp.array2d(dtype=wp.vec2)) -> int:
    """alpha and m from the uniforms u_alpha, u_margin in [0, 1); build the corridor of
    (p_r, p_obj, p_s) in the frame of corridor_axis (u_mix, u_angle: uniforms) and write it as the
    active corridor and as sequence slot 0 with its sub-goal. With walkround_clearance > 0 the
    bounding box also holds the walk round the box (walkround_bounds: the stance behind it and the
    pass beside it):
    the corridor then admits the path a robot that is not behind the box must take
    (CorridorConfig.walkround_clearance); the clearance of this corridor is drawn
    U[walkround_clearance_min, walkround_clearance] from the uniform u_clear (equal ends: that
    value; CorridorConfig.walkround_clearance_min), the distance s = box_half + c at least 0.
    A box already within goal_tolerance of the final goal gets p_s = p_goal (alpha = 1: the final
    goal is the local goal). Returns 0 (the sequence index)."""
    alpha = task_sampling.alpha_from_uniform(u_alpha, zeta)
    m = task_sampling.margin_from_uniform(u_margin, margin_lo, margin_hi)
    p_s = subgoal(p_obj, p_goal, alpha)
    if wp.length(p_goal - p_obj) <= goal_tolerance:
        p_s = p_goal
    d_push = push_direction(p_r, p_obj, p_goal)
    d = corridor_axis(d_push, u_mix, u_angle, random_axis_fraction)
    b = corridor_bounds(p_r, p_obj, p_s, d, m)
    if walkround_clearance > 0.0:
        c = walkround_clearance_min + (walkround_clearance - walkround_clearance_min) * u_clear
        # a negative c brings the two points into the box: at s = 0 they add nothing
        b = walkround_bounds(b, p_r, p_obj, d_push, d, wp.max(box_half + c, 0.0), m)
    for i in range(4):
        v = corridor_vertex(p_obj, d, b, i)
        corridor_out[env, i] = v
        seq_vertices_out[env, 0, i] = v
    local_goal_out[env] = p_s
    seq_goals_out[env, 0] = p_s
    return 0


@wp.func
def store_two_corridors(env: int, p_obj: wp.vec2, d0: wp.vec2, b0: wp.vec4, c: wp.vec2,
                        d1: wp.vec2, b1: wp.vec4, g: wp.vec2,
                        final_goal_out: wp.array(dtype=wp.vec2),
                        corridor_out: wp.array2d(dtype=wp.vec2),
                        local_goal_out: wp.array(dtype=wp.vec2),
                        seq_vertices_out: wp.array3d(dtype=wp.vec2),
                        seq_goals_out: wp.array2d(dtype=wp.vec2)) -> int:
    """Write a two-corridor task: corridor 0 (bounds b0 in the frame d0 about p_obj, local goal
    c) active, corridor 1 (bounds b1 in the frame d1 about c, local goal g = the final goal)
    next. Returns the sequence length 2."""
    for i in range(4):
        v0 = corridor_vertex(p_obj, d0, b0, i)
        corridor_out[env, i] = v0
        seq_vertices_out[env, 0, i] = v0
        seq_vertices_out[env, 1, i] = corridor_vertex(c, d1, b1, i)
    seq_goals_out[env, 0] = c
    seq_goals_out[env, 1] = g
    local_goal_out[env] = c
    final_goal_out[env] = g
    return 2


@wp.func
def store_corner_task(env: int, u_l1: float, u_l2: float, u_side: float, m: float,
                      box_half: float, stance: float, p_r: wp.vec2, p_obj: wp.vec2,
                      final_goal_out: wp.array(dtype=wp.vec2),
                      corridor_out: wp.array2d(dtype=wp.vec2),
                      local_goal_out: wp.array(dtype=wp.vec2),
                      seq_vertices_out: wp.array3d(dtype=wp.vec2),
                      seq_goals_out: wp.array2d(dtype=wp.vec2)) -> int:
    """A perpendicular-turn training task (the paper's failure case, CorridorConfig
    .corner_fraction):
    push on along d0 = unit(p_obj - p_r) for L1 ~ U[0.8, 1.6] m to the turn c, then along
    n = +-perp(d0) for L2 ~ U[0.8, 2.0] m to the final goal g. Corridor 0 holds robot, box and c
    (local goal c); corridor 1 holds c, g, the robot behind the box at the turn (c - d0 s) and the
    pushing stance for the new direction (c - n s), s = box_half + stance
    (CorridorConfig.corner_stance), so the robot can walk round the box inside the corridors.
    Both are grown by m. Returns the sequence length 2."""
    d0 = push_direction(p_r, p_obj, p_obj)
    c = p_obj + (0.8 + 0.8 * u_l1) * d0
    n = perp(d0)
    if u_side < 0.5:
        n = -n
    g = c + (0.8 + 1.2 * u_l2) * n
    b0 = corridor_bounds(p_r, p_obj, c, d0, m)
    st = box_half + stance
    b1 = union_bounds(corridor_bounds(c - st * n, c, g, n, m),
                      corridor_bounds(c - st * d0, c, g, n, m))
    return store_two_corridors(env, p_obj, d0, b0, c, n, b1, g, final_goal_out, corridor_out,
                               local_goal_out, seq_vertices_out, seq_goals_out)


@wp.func
def store_handoff_task(env: int, u_l1: float, u_l2: float, u_turn: float, u_app: float,
                       m: float, turn_max: float, approach_max: float, stance: float,
                       s_walk: float, p_r: wp.vec2, p_obj: wp.vec2,
                       final_goal_out: wp.array(dtype=wp.vec2),
                       corridor_out: wp.array2d(dtype=wp.vec2),
                       local_goal_out: wp.array(dtype=wp.vec2),
                       seq_vertices_out: wp.array3d(dtype=wp.vec2),
                       seq_goals_out: wp.array2d(dtype=wp.vec2)) -> int:
    """A two-corridor training task whose second corridor is built as Table XI's (and the
    planner's) are, not around the robot (CorridorConfig.handoff_fraction): push along d0 (the
    robot->box direction turned by U[-approach_max, approach_max]: a robot not behind the box
    walks round it first) for L1 ~ U[0.8, 1.6] m to the local goal c, then along e = d0 turned
    by theta ~ U[-turn_max, turn_max] for L2 ~ U[0.8, 2.0] m to the final goal g. Corridor 0
    holds robot, box, c and the walk round the box (walkround_bounds, s_walk = box half +
    clearance, 0 with clearance 0: none) in the d0 frame; corridor 1 holds c, g and only the
    pushing stance c - stance d0 in the e frame. Both are grown by m. Where the robot really
    stands at the switch is up to the policy. Returns the sequence length 2."""
    d0 = rotate(push_direction(p_r, p_obj, p_obj), approach_max * (2.0 * u_app - 1.0))
    c = p_obj + (0.8 + 0.8 * u_l1) * d0
    e = rotate(d0, turn_max * (2.0 * u_turn - 1.0))
    g = c + (0.8 + 1.2 * u_l2) * e
    b0 = walkround_bounds(corridor_bounds(p_r, p_obj, c, d0, m), p_r, p_obj, d0, d0, s_walk, m)
    b1 = corridor_bounds(c - stance * d0, c, g, e, m)
    return store_two_corridors(env, p_obj, d0, b0, c, e, b1, g, final_goal_out, corridor_out,
                               local_goal_out, seq_vertices_out, seq_goals_out)


@wp.func
def copy_sequence_corridor(env: int, k: int, seq_vertices: wp.array3d(dtype=wp.vec2),
                           seq_goals: wp.array2d(dtype=wp.vec2),
                           corridor_out: wp.array2d(dtype=wp.vec2),
                           local_goal_out: wp.array(dtype=wp.vec2)) -> int:
    """Make sequence entry k the active corridor and local goal. Returns k."""
    for i in range(4):
        corridor_out[env, i] = seq_vertices[env, k, i]
    local_goal_out[env] = seq_goals[env, k]
    return k


@wp.kernel
def reset_corridor(
    # Model:
    seed: int,
    goal_tolerance: float,
    corner_fraction: float,
    corner_stance: float,
    handoff_fraction: float,
    handoff_turn: float,
    handoff_approach: float,
    handoff_stance: float,
    random_axis_fraction: float,
    walkround_clearance: float,
    walkround_clearance_min: float,
    # Data in:
    rng_counter: wp.array(dtype=int),
    env_mask: wp.array(dtype=int),
    external: wp.array(dtype=int),
    base_pos: wp.array(dtype=wp.vec3),
    box_pos: wp.array(dtype=wp.vec3),
    box_size: wp.array(dtype=wp.vec3),
    zeta: wp.array(dtype=float),
    margin_range: wp.array(dtype=float),
    # Data out (seq_* are read for external envs, written for training envs; final_goal is
    # rewritten for corner tasks):
    final_goal: wp.array(dtype=wp.vec2),
    seq_vertices_out: wp.array3d(dtype=wp.vec2),
    seq_goals_out: wp.array2d(dtype=wp.vec2),
    seq_len_out: wp.array(dtype=int),
    seq_index_out: wp.array(dtype=int),
    corridor_out: wp.array2d(dtype=wp.vec2),
    local_goal_out: wp.array(dtype=wp.vec2),
):
    """First corridor of an episode for envs with env_mask = 1: external envs take sequence entry 0,
    training envs draw a sub-goal and corridor (sequence of length 1), or with probability
    ``corner_fraction`` a perpendicular-turn task (sequence of length 2, store_corner_task), with
    probability ``handoff_fraction`` a hand-off task (length 2, store_handoff_task).
    Positions env-local [m]."""
    env = wp.tid()
    if env_mask[env] == 0:
        return
    if external[env] != 0:
        seq_index_out[env] = copy_sequence_corridor(env, 0, seq_vertices_out, seq_goals_out,
                                                    corridor_out, local_goal_out)
        return
    state = task_sampling.rng_state(seed, env, rng_counter[0])
    u_alpha = wp.randf(state)
    u_margin = wp.randf(state)
    u_corner = wp.randf(state)
    seq_index_out[env] = 0
    half = box_half_extent(box_size[env])
    # corner and hand-off tasks share the uniform u_corner: with both fractions 0 the training
    # corridors are drawn as before these options existed
    if u_corner < corner_fraction + handoff_fraction:
        m = task_sampling.margin_from_uniform(u_margin, margin_range[0], margin_range[1])
        u1 = wp.randf(state)
        u2 = wp.randf(state)
        u3 = wp.randf(state)
        p_r = xy(base_pos[env])
        p_obj = xy(box_pos[env])
        if u_corner < corner_fraction:
            seq_len_out[env] = store_corner_task(env, u1, u2, u3, m, half, corner_stance, p_r,
                                                 p_obj, final_goal, corridor_out, local_goal_out,
                                                 seq_vertices_out, seq_goals_out)
        else:
            u4 = wp.randf(state)
            # no walk round with clearance 0, as for training corridors
            s_walk = wp.where(walkround_clearance > 0.0, half + walkround_clearance, 0.0)
            seq_len_out[env] = store_handoff_task(env, u1, u2, u3, u4, m, handoff_turn,
                                                  handoff_approach, handoff_stance, s_walk, p_r,
                                                  p_obj, final_goal, corridor_out,
                                                  local_goal_out, seq_vertices_out,
                                                  seq_goals_out)
        return
    u_mix = wp.randf(state)
    u_angle = wp.randf(state)
    u_clear = wp.randf(state)  # drawn last: the draws before it stay those of older versions
    seq_index_out[env] = store_training_corridor(
        env, u_alpha, u_margin, u_mix, u_angle, u_clear, random_axis_fraction, goal_tolerance,
        half, walkround_clearance, walkround_clearance_min,
        xy(base_pos[env]), xy(box_pos[env]), final_goal[env], zeta[0], margin_range[0],
        margin_range[1], corridor_out, local_goal_out, seq_vertices_out, seq_goals_out)
    seq_len_out[env] = 1


@wp.kernel
def resample_corridor(
    # Model:
    seed: int,
    goal_tolerance: float,
    resample_on_reach: int,
    random_axis_fraction: float,
    walkround_clearance: float,
    walkround_clearance_min: float,
    # Data in:
    rng_counter: wp.array(dtype=int),
    goal_reached: wp.array(dtype=int),
    done: wp.array(dtype=int),
    external: wp.array(dtype=int),
    seq_len: wp.array(dtype=int),
    base_pos: wp.array(dtype=wp.vec3),
    box_pos: wp.array(dtype=wp.vec3),
    box_size: wp.array(dtype=wp.vec3),
    final_goal: wp.array(dtype=wp.vec2),
    zeta: wp.array(dtype=float),
    margin_range: wp.array(dtype=float),
    # Data out (seq_* are read for external envs, written for training envs):
    seq_vertices_out: wp.array3d(dtype=wp.vec2),
    seq_goals_out: wp.array2d(dtype=wp.vec2),
    seq_index_out: wp.array(dtype=int),
    corridor_out: wp.array2d(dtype=wp.vec2),
    local_goal_out: wp.array(dtype=wp.vec2),
):
    """Command resampling where goal_reached = 1 and done = 0.

    External envs advance seq_index (unless at the last corridor) and copy that corridor and local
    goal. Training envs (if resample_on_reach) draw a new sub-goal and corridor from the current
    robot and box, unless the local goal already is the final goal (task complete: kept).
    """
    env = wp.tid()
    if goal_reached[env] == 0 or done[env] != 0:
        return
    if external[env] != 0 or seq_len[env] > 1:  # planner sequences and corner tasks step on
        k = seq_index_out[env]
        if k + 1 < seq_len[env]:
            seq_index_out[env] = copy_sequence_corridor(env, k + 1, seq_vertices_out,
                                                        seq_goals_out, corridor_out,
                                                        local_goal_out)
        return
    if resample_on_reach == 0:
        return
    if wp.length(local_goal_out[env] - final_goal[env]) <= MIN_LENGTH:
        return
    state = task_sampling.rng_state(seed, env, rng_counter[0])
    u_alpha = wp.randf(state)
    u_margin = wp.randf(state)
    u_mix = wp.randf(state)
    u_angle = wp.randf(state)
    u_clear = wp.randf(state)  # drawn last: the draws before it stay those of older versions
    seq_index_out[env] = store_training_corridor(
        env, u_alpha, u_margin, u_mix, u_angle, u_clear, random_axis_fraction, goal_tolerance,
        box_half_extent(box_size[env]), walkround_clearance, walkround_clearance_min,
        xy(base_pos[env]), xy(box_pos[env]), final_goal[env], zeta[0], margin_range[0],
        margin_range[1], corridor_out, local_goal_out, seq_vertices_out, seq_goals_out)


def launch_reset_corridor(cfg: CorridorConfig, seed: int, sim, task, env_mask: wp.array) -> None:
    """First corridor of the episode for the envs of env_mask ((N,) int32, 1 = reset)."""
    wp.launch(reset_corridor, dim=task.corridor.shape[0],
              inputs=[task_sampling.salted_seed(seed, task_sampling.SALT_RESET_CORRIDOR),
                      float(cfg.goal_tolerance), float(cfg.corner_fraction),
                      float(cfg.corner_stance), float(cfg.handoff_fraction),
                      float(cfg.handoff_turn), float(cfg.handoff_approach),
                      float(cfg.handoff_stance),
                      float(cfg.random_axis_fraction),
                      float(cfg.walkround_clearance), cfg.walkround_clearance_lo(),
                      sim.rng_counter,
                      env_mask, task.external, sim.base_pos, sim.box_pos, sim.box_size,
                      task.zeta, task.margin_range],
              outputs=[task.final_goal, task.seq_vertices, task.seq_goals, task.seq_len,
                       task.seq_index, task.corridor, task.local_goal],
              device=task.corridor.device)


def launch_resample_corridor(cfg: CorridorConfig, seed: int, sim, task) -> None:
    """Command resampling where task.goal_reached and not task.done."""
    wp.launch(resample_corridor, dim=task.corridor.shape[0],
              inputs=[task_sampling.salted_seed(seed, task_sampling.SALT_RESAMPLE_CORRIDOR),
                      float(cfg.goal_tolerance), int(bool(cfg.resample_on_reach)),
                      float(cfg.random_axis_fraction), float(cfg.walkround_clearance),
                      cfg.walkround_clearance_lo(),
                      sim.rng_counter, task.goal_reached, task.done, task.external, task.seq_len,
                      sim.base_pos, sim.box_pos, sim.box_size, task.final_goal, task.zeta,
                      task.margin_range],
              outputs=[task.seq_vertices, task.seq_goals, task.seq_index, task.corridor,
                       task.local_goal],
              device=task.corridor.device)
