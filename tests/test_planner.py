"""Corridor planner (planner.py): geometry against independent NumPy references, A* on hand-made
grids, and plans that are obstacle-free for the footprint and connected, on the three example
missions and on random maps."""

import math

import numpy as np
import pytest

from corridorpush.evaluation import missions
from corridorpush.evaluation import planner as P

TOL = 1e-9  # planner tolerance [m]: float64 geometry


def _random_rect(rng):
    axis = rng.normal(size=2)
    lo = rng.uniform(-2, 0, size=2)
    hi = lo + rng.uniform(0.1, 3, size=2)
    return P.rect_from_extents(axis, lo[0], hi[0], lo[1], hi[1]) + rng.uniform(-2, 2, size=2)


def _seg_dist_ref(p, a, b):
    """Reference point-segment distance by projection, one point at a time."""
    ab = b - a
    t = 0.0 if ab @ ab == 0 else min(1.0, max(0.0, (p - a) @ ab / (ab @ ab)))
    return float(np.linalg.norm(p - (a + t * ab)))


def test_edge_distances_against_cross_product_reference():
    rng = np.random.default_rng(0)
    for _ in range(20):
        r = _random_rect(rng)
        assert P.is_ccw_convex(r)
        pts = rng.uniform(-5, 5, size=(50, 2))
        got = P.edge_distances(pts, r)
        for k in range(4):
            e, v = r[(k + 1) % 4] - r[k], r[k]
            # CCW: interior is left of each edge, cross(e, p - v) > 0 there; d = -cross / |e|
            ref = -(e[0] * (pts[:, 1] - v[1]) - e[1] * (pts[:, 0] - v[0])) / np.linalg.norm(e)
            np.testing.assert_allclose(got[:, k], ref, atol=TOL)
        assert not P.is_ccw_convex(r[::-1])  # clockwise order is rejected


def test_point_obstacle_distance_against_edge_reference():
    rng = np.random.default_rng(1)
    obs = np.column_stack([rng.uniform(-3, 3, (6, 2)), rng.uniform(0.2, 2, (6, 2)),
                           np.full(6, 0.5), rng.uniform(-math.pi, math.pi, 6)])
    pts = rng.uniform(-5, 5, size=(80, 2))
    got = P.point_obstacle_distance(pts, obs)
    for j, o in enumerate(obs):
        v = P.obstacle_vertices(o)
        for i, p in enumerate(pts):
            ref = 0.0 if P.points_inside(p, v) else min(
                _seg_dist_ref(p, v[k], v[(k + 1) % 4]) for k in range(4))
            assert abs(got[i, j] - ref) < 1e-9


def test_geometry_hand_cases():
    # rect_from_extents along +x: v0 (lo, lo), v1 (hi, lo), v2 (hi, hi), v3 (lo, hi)
    np.testing.assert_allclose(P.rect_from_extents((2, 0), 0, 4, -1, 1),
                               [[0, -1], [4, -1], [4, 1], [0, 1]], atol=TOL)
    sq = np.array([[0.0, 0, 2, 2, 0.5, 0.0]])            # 2 m square at the origin
    # (3, 0): 3 - 1 = 2 m; (3, 3): sqrt(2^2 + 2^2) = 2.8284; (0.5, 0): inside -> 0
    np.testing.assert_allclose(P.point_obstacle_distance([[3, 0], [3, 3], [0.5, 0]], sq)[:, 0],
                               [2.0, math.sqrt(8), 0.0], atol=TOL)
    rot = np.array([[0.0, 0, 2, 2, 0.5, math.pi / 4]])
    # (3, 0) in the 45 deg frame: (3 cos45, -3 sin45) = (2.1213, -2.1213); q = 1.1213 each;
    # distance = 1.1213 sqrt 2 = 1.5858
    assert abs(P.point_obstacle_distance([[3, 0]], rot)[0, 0] - (3 / math.sqrt(2) - 1) *
               math.sqrt(2)) < TOL
    a = P.rect_from_extents((1, 0), 0, 1, 0, 1)
    b = P.rect_from_extents((1, 0), 3, 4, 0, 1)
    assert abs(P.convex_distance(a, b) - 2.0) < TOL      # 3 - 1
    assert P.convex_distance(a, a + 0.5) == 0.0          # overlap
    assert P.convex_distance(a, np.array([[0.5, 0.5]])) == 0.0   # point inside
    # segment (2, 2)-(3, 3) to the unit square: nearest corner (1, 1), sqrt(2)
    assert abs(P.convex_distance(a, np.array([[2.0, 2.0], [3.0, 3.0]])) - math.sqrt(2)) < TOL
    assert P.footprint_radius(0.4, 0.6) == pytest.approx(0.6 / math.sqrt(2), abs=TOL)


def test_convex_distance_against_sampled_boundaries():
    rng = np.random.default_rng(2)

    def boundary(poly, m=200):
        t = np.linspace(0, 1, m, endpoint=False)[:, None]
        return np.concatenate([poly[k] + t * (poly[(k + 1) % 4] - poly[k]) for k in range(4)])

    for _ in range(15):
        A, B = _random_rect(rng), _random_rect(rng) + rng.uniform(-3, 3, 2)
        got = P.convex_distance(A, B)
        sa, sb = boundary(A), boundary(B)
        overlap = P.points_inside(sa, B).any() or P.points_inside(sb, A).any()
        if overlap:
            assert got == 0.0
            continue
        ref = np.linalg.norm(sa[:, None] - sb[None], axis=-1).min()
        step = max(np.linalg.norm(np.diff(sa, axis=0), axis=1).max(),
                   np.linalg.norm(np.diff(sb, axis=0), axis=1).max())
        assert got <= ref + TOL and ref - got <= step   # samples only overestimate


def test_astar_hand_grid():
    free = np.ones((5, 5), bool)
    free[2, 0:4] = False                       # wall at i = 2, open at j = 4
    path = P.astar(free, (0, 0), (4, 0))
    assert path[0] == (0, 0) and path[-1] == (4, 0)
    assert all(free[c] for c in path) and (2, 4) in path
    steps = [abs(a[0] - b[0]) + abs(a[1] - b[1]) for a, b in zip(path, path[1:])]
    # no corner cutting around the wall end (2, 3): from (1, 3) a diagonal to (2, 4) is refused
    # because (2, 3) is blocked, so the way round is (1, 4) -> (2, 4) -> (3, 4)
    assert all(s in (1, 2) for s in steps) and (1, 4) in path and (3, 4) in path
    free[2, 4] = False
    assert P.astar(free, (0, 0), (4, 0)) is None


def _check_plan_independently(plan, obstacles, robot, box, goal):
    assert P.check_corridors(plan.corridors, plan.local_goals, obstacles, robot, box, goal,
                             plan.footprint_radius) == []
    rho = plan.footprint_radius
    for c in plan.corridors:
        # dense points of the rectangle, each >= rho from every obstacle (independent of SAT)
        u = np.linspace(0, 1, 25)
        uu, vv = np.meshgrid(u, u)
        pts = (c[0] + uu.reshape(-1, 1) * (c[1] - c[0]) + vv.reshape(-1, 1) * (c[3] - c[0]))
        if len(obstacles):
            assert P.point_obstacle_distance(pts, obstacles).min() >= rho - 1e-6
    for i in range(len(plan.corridors) - 1):  # consecutive corridors share their local goal
        g = plan.local_goals[i]
        assert P.points_inside(g, plan.corridors[i], 1e-9) and \
            P.points_inside(g, plan.corridors[i + 1], 1e-9)


@pytest.mark.parametrize("name", ["straight_gap", "dogleg", "corner"])
def test_examples_plan_obstacle_free_and_connected(name):
    m = missions.load_mission(f"examples/missions/{name}.json")
    plan = P.plan_corridors(m.obstacles, m.robot_pose[:2], m.box_pos, m.goal, m.box_size,
                            m.bounds, m.planner)
    _check_plan_independently(plan, m.obstacles, m.robot_pose[:2], m.box_pos, m.goal)
    assert len(plan.corridors) in {"straight_gap": (1,), "dogleg": (3,), "corner": (2, 3)}[name]
    if name == "corner":  # the turn through the L adds up to about 90 degrees
        d = np.diff(plan.waypoints, axis=0)
        heading = np.degrees(np.arctan2(d[:, 1], d[:, 0]))
        assert 75 <= heading[-1] - heading[0] <= 105
    if m.corridors is not None:  # the file's own corridors pass the same checks
        _check_plan_independently(m.plan(), m.obstacles, m.robot_pose[:2], m.box_pos, m.goal)


def test_later_corridors_hold_the_robot_at_the_switch():
    """A later corridor holds the robot's spot when it becomes active (stance_distance behind
    the local goal along the previous segment, +-stance_lateral across it) in the segment's
    frame or one turned by up to 30 degrees, pulled in only where no such frame keeps clear of
    the obstacles."""
    # the dogleg: corridor 1's own frame cannot hold the spot 0.6 m behind its start clear of
    # the block (the planner of session 32 pulled the spot in to 0.15 m and the robot stood 0.2
    # m outside for 17-20 steps after the switch); a frame turned by 10-30 degrees holds where
    # the shipped policy's base was at the two switches (session 33: 0.67-0.69 m behind,
    # 0.12-0.13 m to the right / within 0.02 m of the line), more than 0.02 m inside
    m = missions.load_mission("dogleg")
    plan = P.plan_corridors(m.obstacles, m.robot_pose[:2], m.box_pos, m.goal, m.box_size,
                            m.bounds, m.planner)
    w = plan.waypoints
    for i, back, side in ((1, 0.67, -0.13), (1, 0.68, -0.13), (2, 0.69, 0.0), (2, 0.69, -0.02)):
        d = P.unit(w[i] - w[i - 1])
        spot = w[i] - back * d + side * np.array([-d[1], d[0]])
        assert -P.edge_distances(spot, plan.corridors[i]).max() > 0.02, (i, side)
    e0 = plan.corridors[1][1] - plan.corridors[1][0]
    seg = P.unit(w[2] - w[1])
    assert abs(math.degrees(math.atan2(e0[0] * seg[1] - e0[1] * seg[0], e0 @ seg))) >= 9.9
    pts = np.stack([w[1], w[2], w[1] - 0.6 * P.unit(w[1] - w[0])])
    flat = P.rect_from_extents(seg, *P.frame_extents(pts, seg))
    assert P.obstacle_clearance(flat, m.obstacles) < plan.footprint_radius
    with pytest.raises(ValueError, match="planner.stance_lateral"):
        P.PlannerConfig(stance_lateral=-0.1).validate()


def test_random_maps():
    rng = np.random.default_rng(7)
    planned = 0
    for _ in range(8):
        obs = np.column_stack([rng.uniform(-3, 3, (5, 2)), rng.uniform(0.3, 1.5, (5, 2)),
                               np.full(5, 0.5), rng.uniform(-math.pi, math.pi, 5)])
        box, goal = np.array([-3.5, rng.uniform(-2, 2)]), np.array([3.5, rng.uniform(-2, 2)])
        robot = box - [0.7, 0.0]
        try:
            plan = P.plan_corridors(obs, robot, box, goal, 0.4, (-4.5, 4.5, -4, 4))
        except ValueError as e:   # blocked maps and starts too close to an obstacle are fine
            assert "path" in str(e) or "m from obstacle" in str(e) or "rectangle" in str(e)
            continue
        planned += 1
        _check_plan_independently(plan, obs, robot, box, goal)
        assert np.all(np.abs(plan.corridors[..., 0]) <= 4.5 + 1e-6)  # inside the bounds
        assert np.all(np.abs(plan.corridors[..., 1]) <= 4.0 + 1e-6)
    assert planned >= 4, planned


def test_planner_bad_input():
    wall = np.array([[0.0, 0, 0.5, 10, 0.5, 0]])
    with pytest.raises(ValueError, match="no collision-free path"):
        P.plan_corridors(wall, (-3, 0), (-2, 0), (2, 0), 0.4, (-4, 4, -4, 4))
    with pytest.raises(ValueError, match="goal"):
        P.plan_corridors(wall, (-3, 0), (-2, 0), (0.1, 0), 0.4, (-4, 4, -4, 4))
    with pytest.raises(ValueError, match="bounds"):
        P.plan_corridors([], (-3, 0), (-2, 0), (2, 0), 0.4, (4, -4, -4, 4))
    with pytest.raises(ValueError, match="box_start"):
        P.plan_corridors([], (-3, 0), (-9, 0), (2, 0), 0.4, (-4, 4, -4, 4))
    with pytest.raises(ValueError, match="max_corridors"):
        zig = np.array([[-1.0, 1, 0.4, 6, 0.5, 0], [1.0, -1, 0.4, 6, 0.5, 0]])
        P.plan_corridors(zig, (-3.5, -3), (-3, -3), (3, 3), 0.4, (-4, 4, -4, 4),
                         P.PlannerConfig(max_corridors=1))
    with pytest.raises(ValueError, match="planner.clearance"):
        P.PlannerConfig(clearance=0.01).validate()
    with pytest.raises(ValueError, match="planner.resolution"):
        P.PlannerConfig(resolution=0.0).validate()
