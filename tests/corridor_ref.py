"""NumPy reference and Warp probes of the corridor kernels (kernels/corridor.py,
kernels/corridor_tasks.py), shared by tests/test_corridor.py and tests/test_corridor_reset.py."""

import math

import numpy as np
import warp as wp

wp.config.quiet = True
wp.init()

from corridorpush.kernels import corridor  # noqa: E402
from corridorpush.state import allocate_sim_arrays  # noqa: E402
from corridorpush.task_state import allocate_task_arrays  # noqa: E402

TOL = 1e-5
"""Absolute tolerance [m] of every comparison in the corridor tests (float32 kernels vs float64 NumPy)."""
DEV = "cpu"
S = 4  # corridors per sequence in these tests


# ------------------------------------------------------------------------------ NumPy reference
def np_push_direction(p_r, p_obj, p_goal, eps=1e-6):
    g = p_goal - p_obj
    if np.linalg.norm(g) > eps:
        return g / np.linalg.norm(g)
    r = p_obj - p_r
    if np.linalg.norm(r) > eps:
        return r / np.linalg.norm(r)
    return np.array([1.0, 0.0])


def np_corridor(p_r, p_obj, p_s, d, m):
    """Bounding box of (p_r, p_obj, p_s) in the (d, d_perp) frame about p_obj, grown by m."""
    dp = np.array([-d[1], d[0]])
    pts = np.stack([p_r, p_obj, p_s]) - p_obj
    u, v = pts @ d, pts @ dp
    uv = np.array([[u.min() - m, v.min() - m], [u.max() + m, v.min() - m],
                   [u.max() + m, v.max() + m], [u.min() - m, v.max() + m]])
    return p_obj + uv[:, :1] * d + uv[:, 1:] * dp


def np_normals(v, eps=1e-6):
    """Outward unit normals of a CCW quad (4, 2) with the zero-length-edge fallbacks."""
    e = np.roll(v, -1, axis=0) - v
    out = np.zeros((4, 2))
    square = np.array([[0, -1], [1, 0], [0, 1], [-1, 0]], float)
    for i in range(4):
        le, lp, ln = (np.linalg.norm(e[i]), np.linalg.norm(e[i - 1]),
                      np.linalg.norm(e[(i + 1) % 4]))
        if le > eps:
            out[i] = np.array([e[i, 1], -e[i, 0]]) / le
        elif lp > eps:
            out[i] = e[i - 1] / lp
        elif ln > eps:
            out[i] = -e[(i + 1) % 4] / ln
        else:
            out[i] = square[i]
    return out


def np_edge_dist(v, pts):
    """(P, 4) signed distances of points (P, 2) to the edges of quad v (4, 2)."""
    n = np_normals(v)
    return np.einsum("pkj,kj->pk", pts[:, None, :] - v[None], n)


# ------------------------------------------------------------------------------ helpers
@wp.kernel
def build_corridor_probe(
    p_r: wp.array(dtype=wp.vec2), p_obj: wp.array(dtype=wp.vec2), p_goal: wp.array(dtype=wp.vec2),
    alpha: wp.array(dtype=float), margin: wp.array(dtype=float),
    d_out: wp.array(dtype=wp.vec2), p_s_out: wp.array(dtype=wp.vec2),
    vertices_out: wp.array2d(dtype=wp.vec2),
):
    """Runs the building wp.funcs of corridor.py on given inputs."""
    i = wp.tid()
    d = corridor.push_direction(p_r[i], p_obj[i], p_goal[i])
    p_s = corridor.subgoal(p_obj[i], p_goal[i], alpha[i])
    b = corridor.corridor_bounds(p_r[i], p_obj[i], p_s, d, margin[i])
    for k in range(4):
        vertices_out[i, k] = corridor.corridor_vertex(p_obj[i], d, b, k)
    d_out[i] = d
    p_s_out[i] = p_s


def build(p_r, p_obj, p_goal, alpha, margin):
    n = len(p_r)
    arr = [wp.array(np.asarray(x, np.float32).reshape(n, 2), dtype=wp.vec2, device=DEV)
           for x in (p_r, p_obj, p_goal)]
    sc = [wp.array(np.asarray(x, np.float32).reshape(n), dtype=float, device=DEV)
          for x in (alpha, margin)]
    d = wp.zeros(n, dtype=wp.vec2, device=DEV)
    ps = wp.zeros(n, dtype=wp.vec2, device=DEV)
    v = wp.zeros((n, 4), dtype=wp.vec2, device=DEV)
    wp.launch(build_corridor_probe, dim=n, inputs=arr + sc, outputs=[d, ps, v], device=DEV)
    return d.numpy(), ps.numpy(), v.numpy()


def arrays(n):
    sim = allocate_sim_arrays(n, DEV)
    task = allocate_task_arrays(n, S, 2, 19, 5, DEV)
    return sim, task


def set_points(sim, task, corr, robot, box, goal):
    """Write corridor (n, 4, 2), robot / box / local goal (n, 2) into the arrays."""
    n = len(robot)
    pos = np.zeros((n, 3), np.float32)
    pos[:, :2] = robot
    sim.base_pos.assign(pos)
    pos = np.zeros((n, 3), np.float32)
    pos[:, :2] = box
    sim.box_pos.assign(pos)
    task.corridor.assign(np.asarray(corr, np.float32))
    task.local_goal.assign(np.asarray(goal, np.float32))


def geometry(corr, robot, box, goal):
    n = len(robot)
    sim, task = arrays(n)
    set_points(sim, task, corr, robot, box, goal)
    corridor.launch_geometry(sim, task)
    return (task.edge_dist.numpy(), task.edge_normal.numpy(), task.robot_inside.numpy(),
            task.box_inside.numpy())


def rect(center, yaw, half_len, half_wid):
    """CCW rectangle, vertex 0 rear-right of its x-axis."""
    c, s = math.cos(yaw), math.sin(yaw)
    d, dp = np.array([c, s]), np.array([-s, c])
    uv = [(-half_len, -half_wid), (half_len, -half_wid), (half_len, half_wid),
          (-half_len, half_wid)]
    return np.array([center + u * d + v * dp for u, v in uv])
