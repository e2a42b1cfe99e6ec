"""kernels/corridor_tasks.py: corridor resets and resampling, the vertex order by push
direction and the room to walk round the box, against a NumPy reference and hand-worked
cases (CPU Warp)."""

import math

import numpy as np
import pytest
import warp as wp

from corridor_ref import (DEV, S, TOL, arrays, geometry, np_corridor, np_edge_dist,
                          np_push_direction, rect, set_points)
from corridorpush.config import CorridorConfig
from corridorpush.kernels import corridor, corridor_tasks


# ------------------------------------------------------------------------------ reset / resample
def training_setup(n, seed=0, zeta=0.25, margin=(0.2, 0.6)):
    rng = np.random.default_rng(seed)
    sim, task = arrays(n)
    robot, box, goal = rng.uniform(-3, 3, (n, 2)), rng.uniform(-3, 3, (n, 2)), rng.uniform(
        -3, 3, (n, 2))
    set_points(sim, task, np.zeros((n, 4, 2)), robot, box, np.zeros((n, 2)))
    task.final_goal.assign(goal.astype(np.float32))
    task.zeta.assign(np.array([zeta], np.float32))
    task.margin_range.assign(np.array(margin, np.float32))
    return sim, task, robot.astype(np.float32), box.astype(np.float32), goal.astype(np.float32)


def recover_alpha_margin(task, robot, box, goal, i):
    lg = task.local_goal.numpy()[i].astype(float)
    g = goal[i] - box[i]
    alpha = float(np.dot(lg - box[i], g) / np.dot(g, g))
    c = task.corridor.numpy()[i].astype(float)
    # each edge lies exactly m outside the extreme reference point: m_i = -max_p d_i(p)
    m = -np_edge_dist(c, np.stack([robot[i], box[i], lg])).max(axis=0)
    return alpha, m, lg, c


def test_reset_corridor_training_matches_numpy():
    n = 64
    sim, task, robot, box, goal = training_setup(n)
    mask = np.ones(n, np.int32)
    mask[5] = 0
    cfg = CorridorConfig(goal_tolerance=0.05, random_axis_fraction=0.0,
                         walkround_clearance=0.0)  # the paper's corridors
    corridor_tasks.launch_reset_corridor(cfg, 7, sim, task, wp.array(mask, dtype=int, device=DEV))
    alphas = []
    for i in range(n):
        if i == 5:
            assert np.all(task.corridor.numpy()[i] == 0)  # not in the mask: untouched
            continue
        alpha, m, lg, c = recover_alpha_margin(task, robot, box, goal, i)
        alphas.append(alpha)
        assert 0.25 - TOL <= alpha <= 1 + TOL  # U[0.5 - zeta, 1], zeta = 0.25
        np.testing.assert_allclose(lg, box[i] + alpha * (goal[i] - box[i]), atol=TOL)
        np.testing.assert_allclose(m, m[0], atol=TOL)  # one margin for all four edges
        assert 0.2 - TOL <= m[0] <= 0.6 + TOL
        d = np_push_direction(robot[i], box[i], goal[i])
        np.testing.assert_allclose(c, np_corridor(robot[i], box[i], lg, d, m[0]), atol=TOL)
        np.testing.assert_allclose(task.seq_vertices.numpy()[i, 0], c, atol=0)
        np.testing.assert_allclose(task.seq_goals.numpy()[i, 0], lg, atol=0)
    assert np.all(task.seq_index.numpy() == 0) and np.all(task.seq_len.numpy() == 1)
    assert np.ptp(alphas) > 0.3  # alpha is drawn per env, not one value for all
    # reproducible: same seed and counter -> same corridors; another counter -> others
    first = task.corridor.numpy().copy()
    corridor_tasks.launch_reset_corridor(cfg, 7, sim, task, wp.array(mask, dtype=int, device=DEV))
    np.testing.assert_array_equal(task.corridor.numpy(), first)
    sim.rng_counter.assign(np.array([1], np.int32))
    corridor_tasks.launch_reset_corridor(cfg, 7, sim, task, wp.array(mask, dtype=int, device=DEV))
    assert not np.allclose(task.corridor.numpy()[0], first[0])


@pytest.mark.parametrize("fraction", [1.0, 0.5])
def test_reset_corridor_random_axis(fraction):
    """random_axis_fraction of the training corridors are turned about the box by a uniform
    angle: still rectangles holding robot, box and sub-goal with one margin m on every side;
    the others follow the push direction d exactly."""
    n = 256
    sim, task, robot, box, goal = training_setup(n, seed=3)
    cfg = CorridorConfig(goal_tolerance=0.05, random_axis_fraction=fraction,
                         walkround_clearance=0.0)
    ones = wp.array(np.ones(n, np.int32), dtype=int, device=DEV)
    corridor_tasks.launch_reset_corridor(cfg, 11, sim, task, ones)
    angles = []
    for i in range(n):
        alpha, m, lg, c = recover_alpha_margin(task, robot, box, goal, i)
        np.testing.assert_allclose(m, m[0], atol=TOL)   # the margin on all four sides
        assert 0.2 - TOL <= m[0] <= 0.6 + TOL
        e = np.roll(c, -1, axis=0) - c
        np.testing.assert_allclose((e * np.roll(e, -1, axis=0)).sum(1), 0.0, atol=1e-4)  # right angles
        assert (e[:, 0] * np.roll(e, -1, axis=0)[:, 1] - e[:, 1] * np.roll(e, -1, axis=0)[:, 0] > 0).all()  # CCW
        axis = e[0] / np.linalg.norm(e[0])
        d = np_push_direction(robot[i], box[i], goal[i])
        angles.append(math.atan2(d[0] * axis[1] - d[1] * axis[0], float(d @ axis)))
        if abs(angles[-1]) < 1e-4:
            np.testing.assert_allclose(c, np_corridor(robot[i], box[i], lg, d, m[0]), atol=TOL)
    turned = np.abs(np.array(angles)) > 1e-3
    assert abs(turned.mean() - fraction) < 0.1
    # the turned frames cover every direction (uniform angle): each quadrant gets some
    q = np.floor((np.array(angles)[turned] + math.pi) / (math.pi / 2))
    assert len(set(q.astype(int).tolist())) == 4
    with pytest.raises(ValueError, match="corridor.random_axis_fraction"):
        CorridorConfig(random_axis_fraction=1.5).validate()


def test_reset_box_near_final_goal_uses_final_goal():
    # box (1,0), final goal (1.1, 0): 0.1 m <= tolerance 0.25 -> local goal = final goal exactly
    sim, task = arrays(1)
    set_points(sim, task, np.zeros((1, 4, 2)), [[0, 0]], [[1, 0]], [[0, 0]])
    task.final_goal.assign(np.array([[1.1, 0]], np.float32))
    task.margin_range.assign(np.array([0.5, 0.5], np.float32))
    cfg = CorridorConfig(random_axis_fraction=0.0, walkround_clearance=0.0)
    corridor_tasks.launch_reset_corridor(cfg, 0, sim, task, wp.array([1], dtype=int, device=DEV))
    np.testing.assert_array_equal(task.local_goal.numpy()[0], task.final_goal.numpy()[0])
    # d = (1,0); u = (-1, 0, 0.1), v = 0; m = 0.5: u in [-1.5, 0.6], v in [-0.5, 0.5] about (1,0)
    np.testing.assert_allclose(task.corridor.numpy()[0],
                               [[-0.5, -0.5], [1.6, -0.5], [1.6, 0.5], [-0.5, 0.5]], atol=TOL)


def external_setup():
    """2 external envs with a 3-corridor sequence: corridor k = unit square shifted by k in x,
    local goal k = (k + 0.5, 0.5)."""
    sim, task = arrays(2)
    seq = np.zeros((2, S, 4, 2), np.float32)
    goals = np.zeros((2, S, 2), np.float32)
    for k in range(3):
        seq[:, k] = rect(np.array([k + 0.5, 0.5]), 0.0, 0.5, 0.5)
        goals[:, k] = (k + 0.5, 0.5)
    task.seq_vertices.assign(seq)
    task.seq_goals.assign(goals)
    task.seq_len.assign(np.array([3, 3], np.int32))
    task.external.assign(np.array([1, 1], np.int32))
    task.final_goal.assign(goals[:, 2])
    corridor_tasks.launch_reset_corridor(CorridorConfig(), 0, sim, task,
                                         wp.array([1, 1], dtype=int, device=DEV))
    return sim, task, seq, goals


def test_external_reset_copies_first_corridor_and_advance():
    sim, task, seq, goals = external_setup()
    np.testing.assert_array_equal(task.corridor.numpy(), seq[:, 0])
    np.testing.assert_array_equal(task.local_goal.numpy(), goals[:, 0])
    cfg = CorridorConfig()
    # env 0 reached, env 1 reached but done (reset this step): only env 0 advances
    task.goal_reached.assign(np.array([1, 1], np.int32))
    task.done.assign(np.array([0, 1], np.int32))
    corridor_tasks.launch_resample_corridor(cfg, 0, sim, task)
    np.testing.assert_array_equal(task.seq_index.numpy(), [1, 0])
    np.testing.assert_array_equal(task.corridor.numpy()[0], seq[0, 1])
    np.testing.assert_array_equal(task.local_goal.numpy()[0], goals[0, 1])
    np.testing.assert_array_equal(task.corridor.numpy()[1], seq[1, 0])
    # env 0 twice more: index 2 (the last), then it stays at 2
    task.done.assign(np.array([0, 0], np.int32))
    task.goal_reached.assign(np.array([1, 0], np.int32))
    corridor_tasks.launch_resample_corridor(cfg, 0, sim, task)
    corridor_tasks.launch_resample_corridor(cfg, 0, sim, task)
    np.testing.assert_array_equal(task.seq_index.numpy(), [2, 0])
    np.testing.assert_array_equal(task.local_goal.numpy()[0], goals[0, 2])
    # a reset returns to corridor 0
    corridor_tasks.launch_reset_corridor(cfg, 0, sim, task, wp.array([1, 0], dtype=int, device=DEV))
    np.testing.assert_array_equal(task.seq_index.numpy(), [0, 0])
    np.testing.assert_array_equal(task.corridor.numpy()[0], seq[0, 0])


def test_training_resample_rules():
    n = 5
    sim, task, robot, box, goal = training_setup(n, seed=5, zeta=0.0, margin=(0.3, 0.3))
    cfg = CorridorConfig(goal_tolerance=0.25)
    ones = wp.array(np.ones(n, np.int32), dtype=int, device=DEV)
    corridor_tasks.launch_reset_corridor(cfg, 0, sim, task, ones)
    # env 0: reached -> new corridor; env 1: not reached; env 2: reached but done;
    # env 3: the local goal already is the final goal -> kept; env 4: box within tolerance of the
    # final goal -> the new local goal is the final goal
    lg = task.local_goal.numpy()
    lg[3] = goal[3]
    task.local_goal.assign(lg)
    b = np.zeros((n, 3), np.float32)
    b[:, :2] = box
    b[4, :2] = goal[4] + np.array([0.1, 0.0], np.float32)
    sim.box_pos.assign(b)
    before_c, before_g = task.corridor.numpy().copy(), task.local_goal.numpy().copy()
    task.goal_reached.assign(np.array([1, 0, 1, 1, 1], np.int32))
    task.done.assign(np.array([0, 0, 1, 0, 0], np.int32))
    sim.rng_counter.assign(np.array([9], np.int32))
    corridor_tasks.launch_resample_corridor(cfg, 0, sim, task)
    c, g = task.corridor.numpy(), task.local_goal.numpy()
    assert not np.allclose(c[0], before_c[0])
    for i in (1, 2, 3):
        np.testing.assert_array_equal(c[i], before_c[i])
        np.testing.assert_array_equal(g[i], before_g[i])
    np.testing.assert_array_equal(g[4], goal[4])
    # resample_on_reach off: training envs keep their corridor
    before_c = c.copy()
    sim.rng_counter.assign(np.array([10], np.int32))
    corridor_tasks.launch_resample_corridor(CorridorConfig(resample_on_reach=False), 0, sim, task)
    np.testing.assert_array_equal(task.corridor.numpy(), before_c)


@pytest.mark.parametrize("zeta", [0.4, 0.0])
def test_alpha_follows_zeta(zeta):
    n = 256
    sim, task, robot, box, goal = training_setup(n, seed=6, zeta=zeta)
    corridor_tasks.launch_reset_corridor(CorridorConfig(goal_tolerance=0.01), 3, sim, task,
                                         wp.array(np.ones(n, np.int32), dtype=int, device=DEV))
    a = np.array([recover_alpha_margin(task, robot, box, goal, i)[0] for i in range(n)])
    lo = 0.5 - zeta
    assert a.min() >= lo - TOL and a.max() <= 1 + TOL
    # U[lo, 1]: mean (lo + 1) / 2, std (1 - lo) / sqrt(12); 5 standard errors
    assert abs(a.mean() - (lo + 1) / 2) < 5 * (1 - lo) / math.sqrt(12 * n)


# ------------------------------------------------------------------- vertex order by push direction
def order_by_push(corr, robot, box, goal):
    n = len(robot)
    sim, task = arrays(n)
    set_points(sim, task, corr, robot, box, goal)
    corridor.launch_push_order(sim, task)
    corridor.launch_geometry(sim, task)
    return task.corridor.numpy(), task.edge_normal.numpy()


def test_push_order_relabels_a_turned_corridor_like_a_training_one():
    # a corridor built along d = +x (vertex 0 rear-right), listed from each of its 4 vertices:
    # every listing comes back starting at the rear-right vertex (-1, -0.5)
    base = rect(np.array([1.0, 0.0]), 0.0, 2.0, 0.5)
    corr = np.array([np.roll(base, -k, axis=0) for k in range(4)])
    robot, box, goal = [[-0.5, 0.0]] * 4, [[0.0, 0.0]] * 4, [[2.0, 0.0]] * 4
    out, normal = order_by_push(corr, robot, box, goal)
    for k in range(4):
        np.testing.assert_allclose(out[k], base, atol=TOL)
        np.testing.assert_allclose(normal[k], [[0, -1], [1, 0], [0, 1], [-1, 0]], atol=TOL)
    # push along +y: the right side is +x, so the edge x = 3 (old edge 1) becomes edge 0
    out, normal = order_by_push([base], [[0.0, -0.5]], [[0.0, 0.0]], [[0.0, 1.0]])
    np.testing.assert_allclose(out[0], np.roll(base, -1, axis=0), atol=TOL)
    np.testing.assert_allclose(normal[0, 0], [1, 0], atol=TOL)


def test_push_order_random_matches_numpy_and_keeps_the_corridor():
    from corridorpush.deploy.obs_builder import push_order
    rng = np.random.default_rng(11)
    n = 64
    corr = np.array([np.roll(rect(rng.uniform(-2, 2, 2), rng.uniform(-math.pi, math.pi),
                                  rng.uniform(0.3, 3), rng.uniform(0.3, 2)), -rng.integers(4),
                             axis=0) for _ in range(n)])
    robot, box, goal = (rng.uniform(-3, 3, (n, 2)) for _ in range(3))
    out, normal = order_by_push(corr, robot, box, goal)
    cos45 = math.cos(math.pi / 4)
    for i in range(n):
        d = np_push_direction(robot[i], box[i], goal[i])
        right = np.array([d[1], -d[0]])
        # a cyclic relabelling of the same CCW corridor ...
        k = int(np.argmin(np.linalg.norm(corr[i] - out[i, 0], axis=1)))
        np.testing.assert_allclose(out[i], np.roll(corr[i], -k, axis=0), atol=TOL)
        # ... whose edge 0 is the one on the right of the push direction (within 45 degrees)
        assert normal[i, 0] @ right >= cos45 - 1e-5
        np.testing.assert_allclose(out[i], push_order(corr[i], robot[i], box[i], goal[i]),
                                   atol=TOL)
    # idempotent: ordering again changes nothing
    again, _ = order_by_push(out, robot, box, goal)
    np.testing.assert_allclose(again, out, atol=0)
    # the inside flags and the distances as a set do not depend on the order
    d0, _, r0, b0 = geometry(corr, robot, box, goal)
    d1, _, r1, b1 = geometry(out, robot, box, goal)
    np.testing.assert_array_equal(r0, r1)
    np.testing.assert_array_equal(b0, b1)
    np.testing.assert_allclose(np.sort(d0, axis=2), np.sort(d1, axis=2), atol=TOL)


def test_push_order_degenerate_directions():
    from corridorpush.deploy.obs_builder import push_order
    base = rect(np.zeros(2), 0.0, 1.0, 1.0)
    # box at the goal: d = unit(box - robot) = -y, the right side is -x: old edge 3 becomes edge 0
    out, _ = order_by_push([base], [[0.0, 0.5]], [[0.0, 0.0]], [[0.0, 0.0]])
    np.testing.assert_allclose(out[0], np.roll(base, -3, axis=0), atol=TOL)
    # robot, box and goal at one point: d = +x, the order of a corridor built along +x stays
    out, _ = order_by_push([base], [[0.0, 0.0]], [[0.0, 0.0]], [[0.0, 0.0]])
    np.testing.assert_allclose(out[0], base, atol=TOL)
    for r, b, g in (([0.0, 0.5], [0.0, 0.0], [0.0, 0.0]), ([0.0, 0.0], [0.0, 0.0], [0.0, 0.0])):
        want, _ = order_by_push([base], [r], [b], [g])
        np.testing.assert_allclose(push_order(base, np.array(r), np.array(b), np.array(g)),
                                   want[0], atol=TOL)


# ------------------------------------------------------------------------- room to walk round
def walkround_reset(robot, box, goal, box_edge=0.4, clearance=0.35, margin=0.3, seed=0,
                    clearance_min=None):
    n = len(robot)
    sim, task = arrays(n)
    set_points(sim, task, np.zeros((n, 4, 2)), robot, box, np.zeros((n, 2)))
    sim.box_size.assign(np.full((n, 3), box_edge, np.float32))
    task.final_goal.assign(np.asarray(goal, np.float32))
    task.zeta.assign(np.array([0.0], np.float32))
    task.margin_range.assign(np.array([margin, margin], np.float32))
    cfg = CorridorConfig(goal_tolerance=0.05, random_axis_fraction=0.0,
                         walkround_clearance=clearance, walkround_clearance_min=clearance_min)
    cfg.validate()
    corridor_tasks.launch_reset_corridor(cfg, seed, sim, task,
                                         wp.array(np.ones(n, np.int32), dtype=int, device=DEV))
    return task.corridor.numpy().astype(float), task.local_goal.numpy().astype(float)


def test_walkround_hand_worked():
    # robot (0,0), box (1,0), goal (-1,0): the goal lies behind the box, the robot stands on the
    # goal side. d = (-1, 0); s = 0.2 + 0.35 = 0.55: stance (1.55, 0), pass (1, -0.55) (n =
    # perp(d) = (0, -1): the robot is on the line). About the box in the (d, perp d) frame:
    # u in [-0.55, max(1, 2 alpha)] and v in [0, 0.55], grown by 0.3: world x from
    # 1 - (max(1, 2 alpha) + 0.3) to 1.85, y from -0.85 to 0.3.
    c, lg = walkround_reset([[0.0, 0.0]], [[1.0, 0.0]], [[-1.0, 0.0]])
    alpha = (1.0 - lg[0, 0]) / 2.0
    far = 1.0 - (max(1.0, 2.0 * alpha) + 0.3)
    np.testing.assert_allclose(c[0], [[1.85, 0.3], [far, 0.3], [far, -0.85], [1.85, -0.85]],
                               atol=TOL)
    # the paper's corridor: a strip 0.6 m wide, the stance and the pass outside it
    c0, _ = walkround_reset([[0.0, 0.0]], [[1.0, 0.0]], [[-1.0, 0.0]], clearance=0.0)
    np.testing.assert_allclose(c0[0], [[1.3, 0.3], [far, 0.3], [far, -0.3], [1.3, -0.3]],
                               atol=TOL)
    assert np_edge_dist(c0[0], np.array([[1.55, 0.0], [1.0, -0.55]])).max(axis=1).min() > 0
    # a robot already behind the box (goal ahead): the corridor is the paper's
    c1, lg1 = walkround_reset([[0.0, 0.0]], [[1.0, 0.0]], [[3.0, 0.0]])
    d = np.array([1.0, 0.0])
    np.testing.assert_allclose(c1[0], np_corridor(np.zeros(2), np.array([1.0, 0.0]), lg1[0], d,
                                                  0.3), atol=TOL)
    with pytest.raises(ValueError, match="corridor.walkround_clearance"):
        CorridorConfig(walkround_clearance=-0.1).validate()


def test_walkround_clearance_min_draws_the_room_per_corridor():
    """walkround_clearance_min: each corridor's clearance ~ U[min, walkround_clearance]. Goal
    behind the box as in test_walkround_hand_worked: the stance lies at x = 1 + 0.2 + c, so the
    corridor's edge behind the box (grown by the 0.3 m margin) at x = 1.5 + c."""
    n = 256
    robot, box, goal = np.zeros((n, 2)), np.tile([1.0, 0.0], (n, 1)), np.tile([-1.0, 0.0], (n, 1))
    far = walkround_reset(robot, box, goal, clearance_min=0.0)[0][:, :, 0].max(axis=1)
    assert far.min() >= 1.5 - TOL and far.max() <= 1.85 + TOL
    c = far - 1.5                                    # the drawn clearances, U[0, 0.35]
    assert abs(c.mean() - 0.175) < 0.03 and c.min() < 0.05 and c.max() > 0.30
    # min equal to the clearance, or None: no draw, every corridor as before
    for lo in (0.35, None):
        fixed = walkround_reset(robot, box, goal, clearance_min=lo)[0][:, :, 0].max(axis=1)
        np.testing.assert_allclose(fixed, 1.85, atol=TOL)
    # the draw comes after every other one: alpha (the local goal) is the same with or without it
    lg_draw = walkround_reset(robot, box, goal, clearance_min=0.0)[1]
    np.testing.assert_allclose(lg_draw, walkround_reset(robot, box, goal)[1], atol=TOL)
    # a negative min: at c <= -0.2 the two points lie inside the box and add nothing, so the edge
    # stays at the box centre + margin, 1.3 (the paper's corridor), in 0.1 / 0.65 of the draws
    far = walkround_reset(robot, box, goal, clearance_min=-0.3)[0][:, :, 0].max(axis=1)
    assert far.min() >= 1.3 - TOL and far.max() <= 1.85 + TOL
    assert abs(np.mean(far < 1.3 + TOL) - 0.1 / 0.65) < 0.06
    for bad in (-0.4, 0.4, "0.1"):
        with pytest.raises(ValueError, match="corridor.walkround_clearance_min"):
            CorridorConfig(walkround_clearance_min=bad).validate()


def test_walkround_corridors_hold_the_path_round_the_box():
    rng = np.random.default_rng(8)
    n = 128
    robot, box, goal = (rng.uniform(-3, 3, (n, 2)) for _ in range(3))
    c, lg = walkround_reset(robot, box, goal, box_edge=0.5)
    c0, _ = walkround_reset(robot, box, goal, box_edge=0.5, clearance=0.0)
    s = 0.25 + 0.35
    grew = 0
    for i in range(n):
        d = np_push_direction(robot[i], box[i], goal[i])
        n_side = np.array([-d[1], d[0]])
        if (robot[i] - box[i]) @ n_side < 0:
            n_side = -n_side
        pts = [robot[i], box[i], lg[i]]
        if (robot[i] - box[i]) @ d > -s:                 # not yet behind: the walk round
            pts += [box[i] - s * d, box[i] + s * n_side]
        assert np_edge_dist(c[i], np.array(pts)).max() <= TOL
        # the paper's corridor lies inside this one (every vertex of it is inside)
        assert np_edge_dist(c[i], c0[i]).max() <= TOL
        grew += not np.allclose(c[i], c0[i], atol=TOL)
    assert 0.2 * n < grew < n
