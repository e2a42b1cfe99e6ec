"""Perpendicular-turn training tasks (CorridorConfig.corner_fraction), the paper's failure case.

Each corner task is two CCW corridors at a right angle: the first holds robot and box and ends at
the turn (its local goal), the second holds the turn, the final goal and both pushing stances; on
reaching the turn the env steps to the second corridor like a planner's sequence."""

import numpy as np
import pytest
import torch

import corridorpush as cp
from corridorpush.config import RandomizationConfig, SimConfig

N = 4
TOL = 1e-4  # geometry tolerance [m] of this module (float32 corridor arithmetic)


def inside(p, quad):
    e = np.roll(quad, -1, axis=0) - quad
    n = np.stack([e[:, 1], -e[:, 0]], 1) / np.linalg.norm(e, axis=1, keepdims=True)
    return bool(np.max(np.einsum("ij,ij->i", p[None] - quad, n)) <= TOL)


def ccw_convex(quad):
    e = np.roll(quad, -1, axis=0) - quad
    cross = e[:, 0] * np.roll(e, -1, axis=0)[:, 1] - e[:, 1] * np.roll(e, -1, axis=0)[:, 0]
    return bool((cross > 0).all())


def corner_sim(**corridor):
    """N envs on flat ground, every reset a corner task; ``corridor`` overrides CorridorConfig."""
    cfg = SimConfig()
    cfg.terrain.kind = "flat"
    cfg.rand = RandomizationConfig.off()
    cfg.corridor.corner_fraction = 1.0
    for k, v in corridor.items():
        setattr(cfg.corridor, k, v)
    s = cp.Sim(cfg, num_envs=N, device="cpu", seed=5)
    s.reset()
    return s


@pytest.fixture(scope="module")
def sim():
    return corner_sim()


def test_corner_tasks_are_two_perpendicular_corridors(sim):
    v = sim.task_view
    seq = sim.task.torch_views()
    sv = sim.task.arrays.seq_vertices.numpy()
    sg = sim.task.arrays.seq_goals.numpy()
    assert (v["seq_len"].numpy() == 2).all() and (v["seq_index"].numpy() == 0).all()
    robot, box = sim.state.base_pos[:, :2].numpy(), sim.state.box_pos[:, :2].numpy()
    for e in range(N):
        c0, c1, turn, goal = sv[e, 0], sv[e, 1], sg[e, 0], sg[e, 1]
        assert ccw_convex(c0) and ccw_convex(c1)
        assert inside(robot[e], c0) and inside(box[e], c0) and inside(turn, c0)
        assert inside(turn, c1) and inside(goal, c1)
        # the robot's stance behind the box at the turn is in the second corridor too
        d0 = (turn - box[e]) / np.linalg.norm(turn - box[e])
        half = 0.5 * sim.scene.params.box_size[e, 0]
        assert inside(turn - (half + 0.6) * d0, c1)
        # the turn is a right angle, lengths as documented
        d1 = (goal - turn) / np.linalg.norm(goal - turn)
        assert abs(float(d0 @ d1)) < 1e-4
        assert 0.8 - TOL <= np.linalg.norm(turn - box[e]) <= 1.6 + TOL
        assert 0.8 - TOL <= np.linalg.norm(goal - turn) <= 2.0 + TOL
        np.testing.assert_allclose(v["final_goal"][e].numpy(), goal, atol=TOL)
        np.testing.assert_allclose(v["local_goal"][e].numpy(), turn, atol=TOL)
    assert seq["external"].sum() == 0  # still training envs


def test_reaching_the_turn_switches_to_the_second_corridor(sim):
    a, t = sim.arrays, sim.task
    sg = t.arrays.seq_goals.numpy()
    box = sim.state.box_pos.clone()
    box[:, :2] = torch.as_tensor(sg[:, 0])  # every box at its turn (task state only)
    sim.state.box_pos.copy_(box)
    t.compute(a)
    assert (t.torch_views()["goal_reached"].numpy() == 1).all()
    t.arrays.done.zero_()
    t.resample(a)
    v = sim.task_view
    assert (v["seq_index"].numpy() == 1).all()
    np.testing.assert_allclose(v["corridor"].numpy(), t.arrays.seq_vertices.numpy()[:, 1], atol=TOL)
    np.testing.assert_allclose(v["local_goal"].numpy(), sg[:, 1], atol=TOL)
    # on the last corridor a second reach changes nothing
    t.resample(a)
    assert (v["seq_index"].numpy() == 1).all()


def test_corner_fraction_range_checked():
    cfg = SimConfig()
    cfg.corridor.corner_fraction = 1.5
    with pytest.raises(ValueError, match="corridor.corner_fraction"):
        cfg.validate()


@pytest.mark.parametrize("stance", [0.0, 0.6])
def test_corner_stance_sets_the_room_behind_the_turn(stance):
    """corridor.corner_stance: the second corridor reaches half the box + stance + the margin
    behind the turn (along the first push direction), so a small stance trains tight hand-offs."""
    s = corner_sim(corner_stance=stance)
    sv, sg = s.task.arrays.seq_vertices.numpy(), s.task.arrays.seq_goals.numpy()
    lo, hi = s.task.arrays.margin_range.numpy()
    box = s.state.box_pos[:, :2].numpy()
    for e in range(N):
        turn = sg[e, 0]
        d0 = (turn - box[e]) / np.linalg.norm(turn - box[e])
        half = 0.5 * s.scene.params.box_size[e, 0]
        behind = float(np.max((turn - sv[e, 1]) @ d0))     # c1's reach behind the turn [m]
        assert half + stance + lo - TOL <= behind <= half + stance + hi + TOL


def test_corner_stance_range_checked():
    cfg = SimConfig()
    cfg.corridor.corner_stance = -0.1
    with pytest.raises(ValueError, match=r"corridor.corner_stance = -0.1 is outside the allowed "
                                         r"range \[0.0, 2.0\]"):
        cfg.validate()


# ------------------------------------------------------------------ hand-off tasks
def handoff_sim(**corridor):
    """N envs on flat ground, every reset a hand-off task (CorridorConfig.handoff_fraction)."""
    return corner_sim(corner_fraction=0.0, handoff_fraction=1.0, **corridor)


@pytest.mark.parametrize("turn,approach", [(0.0, 0.0), (1.2, 0.0), (1.2, 3.0)])
def test_handoff_tasks_build_the_second_corridor_without_the_robot(turn, approach):
    """corridor.handoff_fraction: corridor 1 is the box, in the frame of turn -> goal, of the turn,
    the goal and the stance handoff_stance behind the turn grown by the margin (Table XI's rule),
    the turn within +-handoff_turn; corridor 0 holds robot, box, turn and the walk round to a
    first push within +-handoff_approach of the robot->box line."""
    stance = 0.4
    s = handoff_sim(handoff_turn=turn, handoff_stance=stance, handoff_approach=approach)
    v = s.task_view
    sv, sg = s.task.arrays.seq_vertices.numpy(), s.task.arrays.seq_goals.numpy()
    lo, hi = s.task.arrays.margin_range.numpy()
    robot, box = s.state.base_pos[:, :2].numpy(), s.state.box_pos[:, :2].numpy()
    assert (v["seq_len"].numpy() == 2).all() and (v["seq_index"].numpy() == 0).all()
    for e in range(N):
        c0, c1, c, g = sv[e, 0], sv[e, 1], sg[e, 0], sg[e, 1]
        assert ccw_convex(c0) and ccw_convex(c1)
        assert inside(robot[e], c0) and inside(box[e], c0) and inside(c, c0)
        d0 = (c - box[e]) / np.linalg.norm(c - box[e])
        d1 = (g - c) / np.linalg.norm(g - c)
        assert float(np.arccos(np.clip(d0 @ d1, -1, 1))) <= turn + 1e-3
        rb = (box[e] - robot[e]) / np.linalg.norm(box[e] - robot[e])
        assert float(np.arccos(np.clip(rb @ d0, -1, 1))) <= approach + 1e-3
        # the stance behind the box for the first push (the end of the walk round) is in c0
        half = 0.5 * s.scene.params.box_size[e, 0]
        assert inside(box[e] - (half + 0.35) * d0, c0) or (box[e] - robot[e]) @ d0 >= half + 0.35
        assert 0.8 - TOL <= np.linalg.norm(c - box[e]) <= 1.6 + TOL
        assert 0.8 - TOL <= np.linalg.norm(g - c) <= 2.0 + TOL
        assert inside(c, c1) and inside(g, c1) and inside(c - stance * d0, c1)
        # every side of corridor 1 lies one margin beyond the three points, in the d1 frame
        pts = np.stack([c - stance * d0, c, g])
        frame = np.stack([d1, [-d1[1], d1[0]]])
        q, p = (c1 - c) @ frame.T, (pts - c) @ frame.T
        for ax in range(2):
            grow_lo = p[:, ax].min() - q[:, ax].min()
            grow_hi = q[:, ax].max() - p[:, ax].max()
            assert lo - TOL <= grow_lo <= hi + TOL and abs(grow_lo - grow_hi) < TOL
        np.testing.assert_allclose(v["final_goal"][e].numpy(), g, atol=TOL)
        np.testing.assert_allclose(v["local_goal"][e].numpy(), c, atol=TOL)


def test_handoff_fraction_zero_leaves_the_training_draws_unchanged():
    """The hand-off branch reuses the corner uniform: with handoff_fraction = 0 every training
    corridor is the one drawn before the option existed (same seed, same vertices)."""
    a = corner_sim(corner_fraction=0.0)
    b = corner_sim(corner_fraction=0.0, handoff_fraction=0.0, handoff_turn=0.3)
    np.testing.assert_array_equal(a.task_view["corridor"].numpy(), b.task_view["corridor"].numpy())
    assert (a.task_view["seq_len"].numpy() == 1).all()


@pytest.mark.parametrize("field,value,match", [
    ("handoff_fraction", 1.2, r"corridor.handoff_fraction = 1.2 is outside the allowed range"),
    ("handoff_turn", 3.5, r"corridor.handoff_turn = 3.5 is outside the allowed range"),
    ("handoff_stance", -0.1, r"corridor.handoff_stance = -0.1 is outside the allowed range"),
    ("handoff_approach", 4.0, r"corridor.handoff_approach = 4(.0)? is outside the allowed range"),
])
def test_handoff_ranges_checked(field, value, match):
    cfg = SimConfig()
    setattr(cfg.corridor, field, value)
    with pytest.raises(ValueError, match=match):
        cfg.validate()


def test_corner_and_handoff_fractions_share_the_resets():
    cfg = SimConfig()
    cfg.corridor.corner_fraction, cfg.corridor.handoff_fraction = 0.6, 0.5
    with pytest.raises(ValueError, match=r"corner_fraction \+ corridor.handoff_fraction = "
                                         r"0.6 \+ 0.5 must be <= 1"):
        cfg.validate()
