"""Safe-corridor geometry on device (section III-B, Tables II and VI).

Conventions (task_state.py, docs/task.md): a corridor is 4 env-local planar vertices [m] in
counter-clockwise order; edge i runs from vertex i to vertex (i + 1) % 4; its outward unit normal is
the edge direction turned clockwise, ``n_i = (e_y, -e_x) / |e|``; the signed distance of a point is
``d_i(p) = (p - v_i) . n_i`` (negative inside). A point is inside iff ``max_i d_i(p) <= EDGE_TOL``:
points on an edge are inside (the tolerance only absorbs float32 rounding of on-edge points).

Training corridors (section III-B): push direction ``d = unit(p_goal - p_obj)``, ``d_perp`` = d
turned counter-clockwise; sub-goal ``p_s = p_obj + alpha (p_goal - p_obj)``; robot, object and
sub-goal are projected on (d, d_perp) about p_obj; the bounding box of the projections grown by the
margin m gives, in that frame, v0 = (u_lo, v_lo), v1 = (u_hi, v_lo), v2 = (u_hi, v_hi),
v3 = (u_lo, v_hi): vertex 0 is rear-right of the push direction, then CCW. Edge 0 is the right
side (normal -d_perp), edge 1 the front (+d), edge 2 the left side (+d_perp), edge 3 the rear (-d).

Which corridor an env has (training draws, corner tasks, planner sequences, command resampling)
is decided in :mod:`kernels.corridor_tasks`.

Degenerate cases: object at the goal (|p_goal - p_obj| <= MIN_LENGTH): d = unit(p_obj - p_r), and
+x if the robot is also there. A zero-length edge (zero margin with collinear points) takes the
direction of the previous edge as its normal (right for a rectangle), else minus the next edge's.
A NaN position is outside.
"""

from __future__ import annotations

import warp as wp

from corridorpush.config import CorridorConfig


EDGE_TOL = wp.constant(1.0e-5)
"""A point with max_i d_i(p) <= EDGE_TOL [m] is inside (on-edge points after float32 rounding)."""
MIN_LENGTH = wp.constant(1.0e-6)
"""Below this length [m] a direction is undefined and the documented fallback is used."""


# ------------------------------------------------------------------------------- wp.func: building
@wp.func
def push_direction(p_r: wp.vec2, p_obj: wp.vec2, p_goal: wp.vec2) -> wp.vec2:
    """Unit push direction, world frame: unit(p_goal - p_obj), else unit(p_obj - p_r), else +x."""
    g = p_goal - p_obj
    lg = wp.length(g)
    if lg > MIN_LENGTH:
        return g / lg
    r = p_obj - p_r
    lr = wp.length(r)
    if lr > MIN_LENGTH:
        return r / lr
    return wp.vec2(1.0, 0.0)


@wp.func
def perp(d: wp.vec2) -> wp.vec2:
    """d turned +90 degrees (counter-clockwise): (-d_y, d_x)."""
    return wp.vec2(-d[1], d[0])


@wp.func
def subgoal(p_obj: wp.vec2, p_goal: wp.vec2, alpha: float) -> wp.vec2:
    """Sub-goal p_s = p_obj + alpha (p_goal - p_obj) [m]."""
    return p_obj + alpha * (p_goal - p_obj)


@wp.func
def corridor_bounds(p_r: wp.vec2, p_obj: wp.vec2, p_s: wp.vec2, d: wp.vec2,
                    margin: float) -> wp.vec4:
    """(u_lo, u_hi, v_lo, v_hi) [m]: bounding box of robot, object, sub-goal in the (d, d_perp)
    frame with origin p_obj, grown by ``margin`` on every side."""
    dp = perp(d)
    # u = (p - p_obj) . d, v = (p - p_obj) . d_perp; the object projects to (0, 0)
    u_r = wp.dot(p_r - p_obj, d)
    v_r = wp.dot(p_r - p_obj, dp)
    u_s = wp.dot(p_s - p_obj, d)
    v_s = wp.dot(p_s - p_obj, dp)
    u_lo = wp.min(0.0, wp.min(u_r, u_s)) - margin
    u_hi = wp.max(0.0, wp.max(u_r, u_s)) + margin
    v_lo = wp.min(0.0, wp.min(v_r, v_s)) - margin
    v_hi = wp.max(0.0, wp.max(v_r, v_s)) + margin
    return wp.vec4(u_lo, u_hi, v_lo, v_hi)


@wp.func
def corridor_vertex(p_obj: wp.vec2, d: wp.vec2, b: wp.vec4, i: int) -> wp.vec2:
    """Vertex i (0..3, CCW from rear-right) of the corridor with bounds b, env-local [m]:
    p_obj + u d + v d_perp with (u, v) = (u_lo, v_lo), (u_hi, v_lo), (u_hi, v_hi), (u_lo, v_hi)."""
    u = b[0]
    if i == 1 or i == 2:
        u = b[1]
    v = b[2]
    if i >= 2:
        v = b[3]
    return p_obj + u * d + v * perp(d)


# ------------------------------------------------------------------------------ wp.func: geometry
@wp.func
def edge_outward_normal(e_prev: wp.vec2, e: wp.vec2, e_next: wp.vec2, i: int) -> wp.vec2:
    """Outward unit normal of CCW edge i with direction e = v_{i+1} - v_i, world frame:
    (e_y, -e_x) / |e|; for |e| <= MIN_LENGTH unit(e_prev), else -unit(e_next), else the normal of
    edge i of an axis-aligned square ((0,-1), (1,0), (0,1), (-1,0))."""
    le = wp.length(e)
    if le > MIN_LENGTH:
        return wp.vec2(e[1], -e[0]) / le
    lp = wp.length(e_prev)
    if lp > MIN_LENGTH:
        return e_prev / lp
    ln = wp.length(e_next)
    if ln > MIN_LENGTH:
        return -e_next / ln
    if i == 0:
        return wp.vec2(0.0, -1.0)
    if i == 1:
        return wp.vec2(1.0, 0.0)
    if i == 2:
        return wp.vec2(0.0, 1.0)
    return wp.vec2(-1.0, 0.0)


@wp.func
def signed_edge_distance(p: wp.vec2, v: wp.vec2, n: wp.vec2) -> float:
    """d(p) = (p - v) . n [m]: negative on the inner side of the edge through v with normal n."""
    return wp.dot(p - v, n)


@wp.func
def xy(p: wp.vec3) -> wp.vec2:
    """Planar part (x, y) of an env-local position [m]."""
    return wp.vec2(p[0], p[1])


@wp.func
def vertex_of(v0: wp.vec2, v1: wp.vec2, v2: wp.vec2, v3: wp.vec2, i: int) -> wp.vec2:
    """v_i of four vertices held in registers (i in 0..3)."""
    if i == 0:
        return v0
    if i == 1:
        return v1
    if i == 2:
        return v2
    return v3


@wp.func
def push_order_start(v0: wp.vec2, v1: wp.vec2, v2: wp.vec2, v3: wp.vec2, d: wp.vec2) -> int:
    """Index k of the edge whose outward normal is closest to -perp(d) (the right-hand side of the
    push direction d); the first such edge on ties. Rotating the vertex order by k makes edge 0
    the right side, edge 1 the front, as in a corridor built along d (``ObservationConfig.
    corridor_order = "push"``)."""
    right = -perp(d)
    best = int(0)
    best_dot = float(-2.0)
    for i in range(4):
        a = vertex_of(v0, v1, v2, v3, (i + 3) % 4)
        b = vertex_of(v0, v1, v2, v3, i)
        c = vertex_of(v0, v1, v2, v3, (i + 1) % 4)
        e = vertex_of(v0, v1, v2, v3, (i + 2) % 4)
        dot = wp.dot(edge_outward_normal(b - a, c - b, e - c, i), right)
        if dot > best_dot + 1.0e-6:
            best_dot = dot
            best = i
    return best


@wp.kernel
def order_corridor_by_push(
    # Data in:
    base_pos: wp.array(dtype=wp.vec3),
    box_pos: wp.array(dtype=wp.vec3),
    local_goal: wp.array(dtype=wp.vec2),
    # Data in and out:
    corridor: wp.array2d(dtype=wp.vec2),
):
    """Rotate the CCW vertex order of each active corridor (N, 4) in place so that vertex 0 starts
    the edge on the right of the push direction d = unit(local goal - box) (push_direction):
    a corridor built along d keeps its order, a corridor in any other frame is relabelled so that
    its vertices mean what they mean in training (edge 0 right, 1 front, 2 left, 3 rear) to within
    45 degrees. The corridor as a set (inside tests, costs) does not change."""
    env = wp.tid()
    v0 = corridor[env, 0]
    v1 = corridor[env, 1]
    v2 = corridor[env, 2]
    v3 = corridor[env, 3]
    d = push_direction(xy(base_pos[env]), xy(box_pos[env]), local_goal[env])
    k = push_order_start(v0, v1, v2, v3, d)
    if k == 0:
        return
    for i in range(4):
        corridor[env, i] = vertex_of(v0, v1, v2, v3, (i + k) % 4)


@wp.kernel
def compute_corridor_geometry(
    # Data in:
    corridor: wp.array2d(dtype=wp.vec2),
    base_pos: wp.array(dtype=wp.vec3),
    box_pos: wp.array(dtype=wp.vec3),
    local_goal: wp.array(dtype=wp.vec2),
    # Data out:
    edge_dist_out: wp.array3d(dtype=float),
    edge_normal_out: wp.array2d(dtype=wp.vec2),
    robot_inside_out: wp.array(dtype=float),
    box_inside_out: wp.array(dtype=float),
):
    """Per env: edge_dist_out (N, 3, 4) signed distance [m] of (robot base, box, local goal) to each
    edge; edge_normal_out (N, 4) outward unit normals, world frame; robot_inside_out and
    box_inside_out (N,) 1 inside / 0 outside."""
    env = wp.tid()
    p_r = xy(base_pos[env])
    p_o = xy(box_pos[env])
    p_g = local_goal[env]
    # inside iff d_i <= EDGE_TOL for every edge (a NaN distance compares false: outside)
    r_in = float(1.0)
    o_in = float(1.0)
    for i in range(4):
        v_prev = corridor[env, (i + 3) % 4]
        v = corridor[env, i]
        v_next = corridor[env, (i + 1) % 4]
        v_next2 = corridor[env, (i + 2) % 4]
        n = edge_outward_normal(v - v_prev, v_next - v, v_next2 - v_next, i)
        edge_normal_out[env, i] = n
        dr = signed_edge_distance(p_r, v, n)
        do = signed_edge_distance(p_o, v, n)
        edge_dist_out[env, 0, i] = dr
        edge_dist_out[env, 1, i] = do
        edge_dist_out[env, 2, i] = signed_edge_distance(p_g, v, n)
        if not (dr <= EDGE_TOL):
            r_in = 0.0
        if not (do <= EDGE_TOL):
            o_in = 0.0
    robot_inside_out[env] = r_in
    box_inside_out[env] = o_in


@wp.kernel
def compute_goal_reached(
    # Model:
    goal_tolerance: float,
    # Data in:
    box_pos: wp.array(dtype=wp.vec3),
    local_goal: wp.array(dtype=wp.vec2),
    final_goal: wp.array(dtype=wp.vec2),
    # Data out:
    goal_reached_out: wp.array(dtype=int),
    final_reached_out: wp.array(dtype=int),
):
    """goal_reached_out / final_reached_out (N,): 1 iff the planar distance of the box centre to the
    local / final goal is <= goal_tolerance [m]."""
    env = wp.tid()
    p_o = xy(box_pos[env])
    goal_reached_out[env] = wp.where(wp.length(local_goal[env] - p_o) <= goal_tolerance, 1, 0)
    final_reached_out[env] = wp.where(wp.length(final_goal[env] - p_o) <= goal_tolerance, 1, 0)


# ------------------------------------------------------------------------------------- launches
def launch_push_order(sim, task) -> None:
    """Rotate the active corridor's vertex order to the push direction, in place
    (order_corridor_by_push; ``sim``: SimArrays, ``task``: TaskArrays)."""
    wp.launch(order_corridor_by_push, dim=task.corridor.shape[0],
              inputs=[sim.base_pos, sim.box_pos, task.local_goal], outputs=[task.corridor],
              device=task.corridor.device)


def launch_geometry(sim, task) -> None:
    """edge_dist, edge_normal, robot_inside, box_inside of the active corridor
    (``sim``: SimArrays, ``task``: TaskArrays)."""
    wp.launch(compute_corridor_geometry, dim=task.corridor.shape[0],
              inputs=[task.corridor, sim.base_pos, sim.box_pos, task.local_goal],
              outputs=[task.edge_dist, task.edge_normal, task.robot_inside, task.box_inside],
              device=task.corridor.device)


def launch_goal_flags(cfg: CorridorConfig, sim, task) -> None:
    """goal_reached and final_reached from the box position (tolerance cfg.goal_tolerance)."""
    wp.launch(compute_goal_reached, dim=task.corridor.shape[0],
              inputs=[float(cfg.goal_tolerance), sim.box_pos, task.local_goal, task.final_goal],
              outputs=[task.goal_reached, task.final_reached], device=task.corridor.device)
