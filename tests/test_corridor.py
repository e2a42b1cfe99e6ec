"""kernels/corridor.py: corridor construction and geometry against a NumPy reference and
hand-worked cases (CPU Warp). Resets, resampling, vertex order and walk-round room:
tests/test_corridor_reset.py."""

import math

import numpy as np

from corridor_ref import (TOL, arrays, build, geometry, np_corridor, np_edge_dist, np_normals,
                          np_push_direction, rect, set_points)
from corridorpush.config import CorridorConfig
from corridorpush.kernels import corridor


# ------------------------------------------------------------------------------ construction
def test_build_matches_numpy_random():
    rng = np.random.default_rng(0)
    n = 64
    p_r, p_obj, p_goal = (rng.uniform(-4, 4, (n, 2)) for _ in range(3))
    alpha, margin = rng.uniform(0.1, 1.0, n), rng.uniform(0.0, 0.6, n)
    d, ps, v = build(p_r, p_obj, p_goal, alpha, margin)
    for i in range(n):
        d_ref = np_push_direction(p_r[i], p_obj[i], p_goal[i])
        ps_ref = p_obj[i] + alpha[i] * (p_goal[i] - p_obj[i])
        np.testing.assert_allclose(d[i], d_ref, atol=TOL)
        np.testing.assert_allclose(ps[i], ps_ref, atol=TOL)
        np.testing.assert_allclose(v[i], np_corridor(p_r[i], p_obj[i], ps_ref, d_ref, margin[i]),
                                   atol=TOL)


def test_build_hand_axis_aligned():
    # robot (0,0), box (1,0), goal (3,0), alpha 0.5 -> p_s = (2,0); d = (1,0), d_perp = (0,1).
    # About p_obj: u = (-1, 0, 1), v = (0, 0, 0); margin 0.5 -> u in [-1.5, 1.5], v in [-0.5, 0.5]
    # vertices = (1,0) + (u, v): (-0.5,-0.5), (2.5,-0.5), (2.5,0.5), (-0.5,0.5)
    d, ps, v = build([[0, 0]], [[1, 0]], [[3, 0]], [0.5], [0.5])
    np.testing.assert_allclose(d[0], [1, 0], atol=TOL)
    np.testing.assert_allclose(ps[0], [2, 0], atol=TOL)
    np.testing.assert_allclose(v[0], [[-0.5, -0.5], [2.5, -0.5], [2.5, 0.5], [-0.5, 0.5]],
                               atol=TOL)


def test_build_hand_rotated_90():
    # robot (0,0), box (0,1), goal (0,3): d = (0,1), d_perp = (-1,0); alpha 0.5 -> p_s = (0,2).
    # u = (-1, 0, 1), v = 0; margin 0.5 -> v0 = (0,1) - 1.5 (0,1) - 0.5 (-1,0) = (0.5, -0.5),
    # v1 = (0,1) + 1.5 (0,1) - 0.5 (-1,0) = (0.5, 2.5), v2 = (-0.5, 2.5), v3 = (-0.5, -0.5)
    _, _, v = build([[0, 0]], [[0, 1]], [[0, 3]], [0.5], [0.5])
    np.testing.assert_allclose(v[0], [[0.5, -0.5], [0.5, 2.5], [-0.5, 2.5], [-0.5, -0.5]],
                               atol=TOL)


def test_build_hand_robot_off_axis():
    # robot (-1, 1), box (0,0), goal (2,0), alpha 1 -> p_s = (2,0); d = (1,0).
    # u = (-1, 0, 2), v = (1, 0, 0); margin 0.25 -> u in [-1.25, 2.25], v in [-0.25, 1.25]
    _, _, v = build([[-1, 1]], [[0, 0]], [[2, 0]], [1.0], [0.25])
    np.testing.assert_allclose(v[0], [[-1.25, -0.25], [2.25, -0.25], [2.25, 1.25],
                                      [-1.25, 1.25]], atol=TOL)


def test_degenerate_object_at_goal():
    # box at the goal: d = unit(p_obj - p_r) = unit((3,4) - (0,0)) = (0.6, 0.8)
    d, ps, _ = build([[0, 0]], [[3, 4]], [[3, 4]], [0.7], [0.3])
    np.testing.assert_allclose(d[0], [0.6, 0.8], atol=TOL)
    np.testing.assert_allclose(ps[0], [3, 4], atol=TOL)
    # box at the goal and robot at the box: d = +x; corridor = square of half-size m about p_obj
    d, _, v = build([[1, 1]], [[1, 1]], [[1, 1]], [0.7], [0.3])
    np.testing.assert_allclose(d[0], [1, 0], atol=TOL)
    np.testing.assert_allclose(v[0], [[0.7, 0.7], [1.3, 0.7], [1.3, 1.3], [0.7, 1.3]], atol=TOL)


def test_zero_margin_collinear_gives_segment_with_defined_normals():
    # robot (0,0), box (1,1), goal (3,3), alpha 0.5 -> p_s = (2,2); all on the line y = x and
    # margin 0: the corridor is the segment (0,0)-(2,2): v0 = v3 = (0,0), v1 = v2 = (2,2).
    _, _, v = build([[0, 0]], [[1, 1]], [[3, 3]], [0.5], [0.0])
    np.testing.assert_allclose(v[0], [[0, 0], [2, 2], [2, 2], [0, 0]], atol=TOL)
    s = 1 / math.sqrt(2)
    # edges 1 and 3 have zero length: normal of edge 1 = unit(e_0) = d = (s, s); of edge 3 =
    # unit(e_2) = -d. Edges 0 and 2: -d_perp = (s, -s) and d_perp = (-s, s).
    robot, box, goal = [[0, 0]], [[1, 1]], [[1.5, 1.5]]
    dist, normal, r_in, b_in = geometry(v, robot, box, goal)
    np.testing.assert_allclose(normal[0], [[s, -s], [s, s], [-s, s], [-s, -s]], atol=TOL)
    np.testing.assert_allclose(normal[0], np_normals(v[0].astype(float)), atol=TOL)
    # box (1,1): d_0 = d_2 = 0 (on the segment), d_1 = ((1,1)-(2,2)).(s,s) = -2s = -1.414,
    # d_3 = ((1,1)-(0,0)).(-s,-s) = -1.414
    np.testing.assert_allclose(dist[0, 1], [0, -2 * s, 0, -2 * s], atol=TOL)
    assert r_in[0] == 1.0 and b_in[0] == 1.0


def test_zero_margin_points_on_boundary_are_inside():
    rng = np.random.default_rng(1)
    n = 16
    p_r, p_obj, p_goal = (rng.uniform(-3, 3, (n, 2)) for _ in range(3))
    alpha = rng.uniform(0.1, 1.0, n)
    _, ps, v = build(p_r, p_obj, p_goal, alpha, np.zeros(n))
    dist, _, r_in, b_in = geometry(v, p_r, p_obj, ps)
    # every reference point lies inside or on the zero-margin box, and one of them on each edge
    assert np.all(r_in == 1.0) and np.all(b_in == 1.0)
    assert np.all(dist.max(axis=1) > -TOL)
    assert np.all(dist <= TOL)


# ------------------------------------------------------------------------------ geometry
def test_geometry_matches_numpy_random():
    rng = np.random.default_rng(2)
    n = 48
    corr = []
    for i in range(n):
        if i % 2 == 0:  # rotated rectangles
            corr.append(rect(rng.uniform(-2, 2, 2), rng.uniform(-math.pi, math.pi),
                             rng.uniform(0.3, 3), rng.uniform(0.2, 1.5)))
        else:  # general convex quads: 4 increasing angles on a circle
            a = np.sort(rng.uniform(0, 2 * math.pi, 4))
            r = rng.uniform(0.5, 3)
            corr.append(rng.uniform(-2, 2, 2) + r * np.stack([np.cos(a), np.sin(a)], 1))
    corr = np.array(corr)
    robot, box, goal = (rng.uniform(-4, 4, (n, 2)) for _ in range(3))
    dist, normal, r_in, b_in = geometry(corr, robot, box, goal)
    for i in range(n):
        c = corr[i].astype(np.float32).astype(float)
        ref = np_edge_dist(c, np.stack([robot[i], box[i], goal[i]]))
        np.testing.assert_allclose(dist[i], ref, atol=TOL)
        np.testing.assert_allclose(normal[i], np_normals(c), atol=TOL)
        for flag, row in ((r_in[i], ref[0]), (b_in[i], ref[1])):
            if abs(row.max()) > 1e-3:  # away from the boundary the flags must agree exactly
                assert flag == float(row.max() <= 0)
    assert 0 < r_in.sum() < n  # the draw holds points inside and outside


def test_geometry_hand_rotated_45():
    # square of side sqrt(2) rotated 45 deg: (1,0), (2,1), (1,2), (0,1), CCW.
    # edge 0: e = (1,1), n = (1,-1)/sqrt2. robot (1.5, 0.5) = midpoint of edge 0 -> d_0 = 0: inside.
    # box (1,1) centre: d_i = -1/sqrt2 = -0.7071 for every edge. goal (2,0):
    # d_0 = ((2,0)-(1,0)).(1,-1)/sqrt2 = 0.7071 > 0: outside.
    corr = [[[1, 0], [2, 1], [1, 2], [0, 1]]]
    dist, normal, r_in, b_in = geometry(corr, [[1.5, 0.5]], [[1, 1]], [[2, 0]])
    s = 1 / math.sqrt(2)
    np.testing.assert_allclose(normal[0], [[s, -s], [s, s], [-s, s], [-s, -s]], atol=TOL)
    np.testing.assert_allclose(dist[0, 1], [-s] * 4, atol=TOL)
    assert abs(dist[0, 0, 0]) < TOL
    np.testing.assert_allclose(dist[0, 2, 0], s, atol=TOL)
    assert r_in[0] == 1.0 and b_in[0] == 1.0


def test_points_on_edges_and_vertices_of_rotated_corridors_are_inside():
    rng = np.random.default_rng(3)
    n = 32
    corr = np.array([rect(rng.uniform(-2, 2, 2), rng.uniform(-math.pi, math.pi),
                          rng.uniform(0.5, 3), rng.uniform(0.3, 1)) for _ in range(n)])
    k = rng.integers(0, 4, n)
    t = rng.uniform(0, 1, n)
    a, b = corr[np.arange(n), k], corr[np.arange(n), (k + 1) % 4]
    on_edge = a + t[:, None] * (b - a)
    vertex = corr[np.arange(n), rng.integers(0, 4, n)]
    _, _, r_in, b_in = geometry(corr, on_edge, vertex, on_edge)
    assert np.all(r_in == 1.0) and np.all(b_in == 1.0)
    # 1 mm outward of the edge is outside
    n_out = np.array([np_normals(c)[j] for c, j in zip(corr, k)])
    _, _, r_in, _ = geometry(corr, on_edge + 1e-3 * n_out, vertex, on_edge)
    assert np.all(r_in == 0.0)


def test_very_long_corridor():
    # robot (0,0), box (1,0), goal (100,0), alpha 1, margin 0.3: about p_obj u = (-1, 0, 99),
    # so u in [-1.3, 99.3], v in [-0.3, 0.3]; world x = 1 + u in [-0.3, 100.3]
    _, _, v = build([[0, 0]], [[1, 0]], [[100, 0]], [1.0], [0.3])
    np.testing.assert_allclose(v[0], [[-0.3, -0.3], [100.3, -0.3], [100.3, 0.3], [-0.3, 0.3]],
                               atol=TOL)  # float32 spacing at 100 m is 7.6e-6 m
    # 1 cm short of the far end: inside (d_1 = -0.01); 1 cm beyond: outside (d_1 = +0.01)
    dist, _, r_in, b_in = geometry(v, [[100.29, 0.0]], [[100.31, 0.0]], [[50.0, 0.29]])
    np.testing.assert_allclose(dist[0, 0, 1], -0.01, atol=1e-4)
    np.testing.assert_allclose(dist[0, 1, 1], 0.01, atol=1e-4)
    assert r_in[0] == 1.0 and b_in[0] == 0.0
    np.testing.assert_allclose(dist[0, 2, 2], -0.01, atol=1e-4)


def test_nan_position_is_outside():
    corr = [rect(np.zeros(2), 0.0, 1.0, 1.0)]
    _, _, r_in, b_in = geometry(corr, [[np.nan, 0.0]], [[0.0, 0.0]], [[0.0, 0.0]])
    assert r_in[0] == 0.0 and b_in[0] == 1.0


def test_goal_flags_match_numpy_and_hand_case():
    rng = np.random.default_rng(4)
    n = 40
    sim, task = arrays(n)
    box = rng.uniform(-1, 1, (n, 2))
    local, final = rng.uniform(-1, 1, (n, 2)), rng.uniform(-1, 1, (n, 2))
    # hand case env 0: box (0,0), local goal (0.3, 0.4) at distance 0.5, tolerance 0.5: reached
    # (boundary counts); final goal (0.6, 0.8) at distance 1.0: not reached
    box[0], local[0], final[0] = (0, 0), (0.3, 0.4), (0.6, 0.8)
    set_points(sim, task, np.zeros((n, 4, 2)), np.zeros((n, 2)), box, local)
    task.final_goal.assign(final.astype(np.float32))
    cfg = CorridorConfig(goal_tolerance=0.5)
    corridor.launch_goal_flags(cfg, sim, task)
    b32 = box.astype(np.float32)
    ref_l = np.linalg.norm(local.astype(np.float32) - b32, axis=1) <= 0.5
    ref_f = np.linalg.norm(final.astype(np.float32) - b32, axis=1) <= 0.5
    np.testing.assert_array_equal(task.goal_reached.numpy()[1:], ref_l[1:])
    np.testing.assert_array_equal(task.final_reached.numpy(), ref_f)
    assert task.goal_reached.numpy()[0] == 1 and task.final_reached.numpy()[0] == 0
