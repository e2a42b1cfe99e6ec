"""kernels/task_sampling.py against NumPy and hand-worked cases (CPU Warp)."""

import math

import numpy as np
import pytest
import warp as wp

wp.config.quiet = True
wp.init()

from corridorpush.config import CorridorConfig  # noqa: E402
from corridorpush.kernels import task_sampling  # noqa: E402
from corridorpush.task_state import allocate_task_arrays  # noqa: E402

TOL = 1e-5
"""Absolute tolerance of every comparison in this module (float32 kernels vs float64 NumPy)."""
DEV = "cpu"


@wp.kernel
def map_uniform_probe(
    u: wp.array(dtype=float), zeta: wp.array(dtype=float), lo: wp.array(dtype=float),
    hi: wp.array(dtype=float), origin: wp.array(dtype=wp.vec2), bearing: wp.array(dtype=float),
    alpha_out: wp.array(dtype=float), margin_out: wp.array(dtype=float),
    offset_out: wp.array(dtype=wp.vec2),
):
    i = wp.tid()
    alpha_out[i] = task_sampling.alpha_from_uniform(u[i], zeta[i])
    margin_out[i] = task_sampling.margin_from_uniform(u[i], lo[i], hi[i])
    offset_out[i] = task_sampling.polar_offset(origin[i], bearing[i], hi[i])


def probe(u, zeta, lo, hi, origin, bearing):
    n = len(u)
    f = [wp.array(np.asarray(x, np.float32), dtype=float, device=DEV) for x in (u, zeta, lo, hi)]
    o = wp.array(np.asarray(origin, np.float32), dtype=wp.vec2, device=DEV)
    b = wp.array(np.asarray(bearing, np.float32), dtype=float, device=DEV)
    outs = [wp.zeros(n, dtype=float, device=DEV), wp.zeros(n, dtype=float, device=DEV),
            wp.zeros(n, dtype=wp.vec2, device=DEV)]
    wp.launch(map_uniform_probe, dim=n, inputs=f + [o, b], outputs=outs, device=DEV)
    return [x.numpy() for x in outs]


def test_uniform_maps_match_numpy():
    rng = np.random.default_rng(0)
    n = 100
    u, zeta = rng.uniform(0, 1, n), rng.uniform(0, 0.5, n)
    lo = rng.uniform(0, 0.3, n)
    hi = lo + rng.uniform(0, 0.5, n)
    origin, bearing = rng.uniform(-3, 3, (n, 2)), rng.uniform(-math.pi, math.pi, n)
    alpha, margin, off = probe(u, zeta, lo, hi, origin, bearing)
    np.testing.assert_allclose(alpha, (0.5 - zeta) + u * (0.5 + zeta), atol=TOL)
    np.testing.assert_allclose(margin, lo + u * (hi - lo), atol=TOL)
    np.testing.assert_allclose(off, origin + hi[:, None] * np.stack([np.cos(bearing),
                                                                     np.sin(bearing)], 1),
                               atol=TOL)


def test_uniform_maps_hand_cases():
    # zeta 0.4: alpha = 0.1 + u 0.9 -> u = 0: 0.1, u = 0.5: 0.55; zeta 0: alpha = 0.5 + 0.5 u
    # margin (0.2, 0.6), u = 0.25: 0.2 + 0.25 * 0.4 = 0.3
    # polar offset of (1, 2) at bearing pi/2, distance hi = 3: (1, 2) + 3 (0, 1) = (1, 5)
    alpha, margin, off = probe([0.0, 0.5, 0.25], [0.4, 0.4, 0.0], [0.2, 0.2, 0.2],
                               [0.6, 0.6, 3.0], [[0, 0], [0, 0], [1, 2]], [0, 0, math.pi / 2])
    np.testing.assert_allclose(alpha, [0.1, 0.55, 0.625], atol=TOL)
    np.testing.assert_allclose(margin[:2], [0.2, 0.4], atol=TOL)
    np.testing.assert_allclose(off[2], [1, 5], atol=TOL)


def wrap(a):
    return (a + math.pi) % (2 * math.pi) - math.pi


def goal_gamma(robot, box, goal):
    """Box->goal bearing about the robot->box line [rad], wrapped into [-pi, pi)."""
    rb, bg = box - robot[:, :2], goal - box
    return wrap(np.arctan2(bg[:, 1], bg[:, 0]) - np.arctan2(rb[:, 1], rb[:, 0]))


def spawn(n, mask, external=None, counter=0, seed=0, cfg=None):
    task = allocate_task_arrays(n, 2, 1, 19, 5, DEV)
    if external is not None:
        task.external.assign(np.asarray(external, np.int32))
    rc = wp.array([counter], dtype=int, device=DEV)
    task_sampling.launch_sample_spawn(cfg or CorridorConfig(), seed, rc,
                                      wp.array(np.asarray(mask, np.int32), dtype=int, device=DEV),
                                      task)
    return task.spawn_robot.numpy(), task.spawn_box.numpy(), task.final_goal.numpy()


def test_spawn_follows_config():
    n = 512
    cfg = CorridorConfig(box_distance=(0.6, 1.6), box_bearing=math.pi / 4,
                         goal_distance=(1.0, 4.0), goal_angle=math.pi / 6)
    robot, box, goal = spawn(n, np.ones(n), cfg=cfg)
    np.testing.assert_array_equal(robot[:, :2], 0.0)  # robot at the env origin
    yaw = robot[:, 2]
    assert yaw.min() >= -math.pi and yaw.max() <= math.pi
    rb = box - robot[:, :2]
    rho_b = np.linalg.norm(rb, axis=1)
    assert rho_b.min() >= 0.6 - TOL and rho_b.max() <= 1.6 + TOL
    beta = wrap(np.arctan2(rb[:, 1], rb[:, 0]) - yaw)  # box bearing about the robot heading
    assert np.abs(beta).max() <= math.pi / 4 + TOL
    bg = goal - box
    rho_g = np.linalg.norm(bg, axis=1)
    assert rho_g.min() >= 1.0 - TOL and rho_g.max() <= 4.0 + TOL
    assert np.abs(goal_gamma(robot, box, goal)).max() <= math.pi / 6 + TOL
    # uniform draws: means within 5 standard errors (U[a, b]: mean (a+b)/2, std (b-a)/sqrt 12)
    se = 1 / math.sqrt(12 * n)
    assert abs(yaw.mean()) < 5 * 2 * math.pi * se
    assert abs(rho_b.mean() - 1.1) < 5 * 1.0 * se
    assert abs(beta.mean()) < 5 * (math.pi / 2) * se
    assert abs(rho_g.mean() - 2.5) < 5 * 3.0 * se
    # the draws span their ranges (not one value for every env)
    assert np.ptp(yaw) > 5.0 and np.ptp(rho_g) > 2.5


def test_spawn_hand_case_zero_width_ranges():
    # zero-width ranges: box 1.0 m straight ahead of the robot heading, goal 2.0 m further on the
    # robot->box line: p_b = (cos psi, sin psi), p_g = 3 (cos psi, sin psi)
    cfg = CorridorConfig(box_distance=(1.0, 1.0), box_bearing=0.0, goal_distance=(2.0, 2.0),
                         goal_angle=0.0)
    robot, box, goal = spawn(8, np.ones(8), cfg=cfg)
    h = np.stack([np.cos(robot[:, 2]), np.sin(robot[:, 2])], 1)
    np.testing.assert_allclose(box, h, atol=TOL)
    np.testing.assert_allclose(goal, 3 * h, atol=TOL)


def test_spawn_mask_external_and_reproducibility():
    n = 6
    mask = [1, 1, 0, 1, 0, 1]
    external = [0, 1, 0, 0, 0, 0]
    robot, box, goal = spawn(n, mask, external)
    # env 1 is external, envs 2 and 4 are not in the mask: untouched (zeros)
    for i in (1, 2, 4):
        assert np.all(robot[i] == 0) and np.all(box[i] == 0) and np.all(goal[i] == 0)
    for i in (0, 3, 5):
        assert np.linalg.norm(box[i]) > 0.5
    # same seed and counter: same draws; another counter or seed: different draws
    r2, b2, g2 = spawn(n, mask, external)
    np.testing.assert_array_equal(b2, box)
    _, b3, _ = spawn(n, mask, external, counter=1)
    _, b4, _ = spawn(n, mask, external, seed=1)
    assert not np.allclose(b3[0], box[0]) and not np.allclose(b4[0], box[0])
    # envs draw independently
    assert not np.allclose(box[0], box[3])


def test_salted_seed_wraps_into_int32():
    assert task_sampling.salted_seed(5, 7) == 12
    assert task_sampling.salted_seed(2**31 - 1, 1) == -2**31
    assert task_sampling.salted_seed(-2**31, -1) == 2**31 - 1
    salts = {task_sampling.SALT_SPAWN, task_sampling.SALT_RESET_CORRIDOR,
             task_sampling.SALT_RESAMPLE_CORRIDOR}
    assert len(salts) == 3


def test_goal_behind_fraction_draws_the_back_sector():
    n = 4000
    robot0, box0, goal0 = spawn(n, np.ones(n))
    g0 = goal_gamma(robot0, box0, goal0)
    # f = 0 (default): |gamma| ~ U[0, pi], a quarter beyond 135 degrees (binomial, 5 sigma)
    sd = math.sqrt(0.25 * 0.75 / n)
    assert abs(np.mean(np.abs(g0) >= 0.75 * math.pi) - 0.25) < 5 * sd
    f = 0.6
    robot, box, goal = spawn(n, np.ones(n), cfg=CorridorConfig(goal_behind_fraction=f))
    # the robot, box and goal distance draws come before the new one: all unchanged
    np.testing.assert_array_equal(robot, robot0)
    np.testing.assert_array_equal(box, box0)
    np.testing.assert_allclose(np.linalg.norm(goal - box, axis=1),
                               np.linalg.norm(goal0 - box0, axis=1), atol=TOL)
    g = goal_gamma(robot, box, goal)
    back = np.abs(g) >= 0.75 * math.pi - TOL
    p = 0.25 + 0.75 * f
    assert abs(back.mean() - p) < 5 * math.sqrt(p * (1 - p) / n)
    # a redrawn gamma keeps the sign of the uniform one and maps |2u - 1| onto [135, 180] deg:
    # (so almost every redrawn env moves, in the back sector already or not): the envs that
    # changed, a share f of them, are all back-sector ones, on both sides equally often
    changed = np.abs(wrap(g - g0)) > 1e-4
    assert np.all(back[changed])
    assert abs(changed.mean() - f) < 5 * math.sqrt(f * (1 - f) / n)
    np.testing.assert_array_equal(np.sign(g[changed]), np.sign(g0[changed]))
    assert abs(np.mean(g[back] > 0) - 0.5) < 5 * math.sqrt(0.25 / back.sum())
    # within the back sector |gamma| is uniform on [135, 180] deg: mean 157.5 deg
    gb = np.abs(g[back])
    assert abs(gb.mean() - 0.875 * math.pi) < 5 * (0.25 * math.pi) / math.sqrt(12 * back.sum())
    # f = 1: every goal behind the box
    robot, box, goal = spawn(n, np.ones(n), cfg=CorridorConfig(goal_behind_fraction=1.0))
    assert np.all(np.abs(goal_gamma(robot, box, goal)) >= 0.75 * math.pi - TOL)


def test_goal_behind_config_checked():
    with pytest.raises(ValueError, match=r"corridor.goal_behind_fraction = 1.5 .*\[0.0, 1.0\]"):
        CorridorConfig(goal_behind_fraction=1.5).validate()
    with pytest.raises(ValueError, match=r"corridor.goal_behind_angle = -0.1"):
        CorridorConfig(goal_behind_angle=-0.1).validate()
    with pytest.raises(ValueError,
                       match="corridor.goal_behind_angle .* must be <= corridor.goal_angle"):
        CorridorConfig(goal_angle=math.pi / 2, goal_behind_fraction=0.3).validate()
    # without behind-the-box resets the angle is unused: a narrow goal_angle stays allowed
    CorridorConfig(goal_angle=math.pi / 2).validate()
