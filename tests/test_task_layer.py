"""corridorpush/task.py (TaskLayer, set_task, episode sums) and corridorpush/curriculum.py."""

import math

import numpy as np
import pytest
import torch
import warp as wp

wp.config.quiet = True
wp.init()

from corridorpush.config import COST_NAMES, REWARD_NAMES, CorridorConfig, SimConfig  # noqa: E402
from corridorpush.curriculum import Curriculum  # noqa: E402
from corridorpush.state import allocate_sim_arrays  # noqa: E402
from corridorpush.task import EPISODE_SUM_NAMES, TaskLayer  # noqa: E402

TOL = 1e-5
"""Absolute tolerance of every float comparison in this module."""
DEV = "cpu"
N = 4


def layer(n=N, **cfg_kw):
    cfg = SimConfig(num_envs=n, max_corridors=4, **cfg_kw)
    sim = allocate_sim_arrays(n, DEV)
    return TaskLayer(cfg, n, DEV, seed=1), sim


def mask(*bits):
    return wp.array(np.asarray(bits, np.int32), dtype=int, device=DEV)


def place(sim, robot, box):
    """Put the robot base (z 0.3) and the box (z 0.2) at planar positions (n, 2)."""
    p = np.zeros((len(robot), 3), np.float32)
    p[:, :2], p[:, 2] = robot, 0.3
    sim.base_pos.assign(p)
    p = np.zeros((len(box), 3), np.float32)
    p[:, :2], p[:, 2] = box, 0.2
    sim.box_pos.assign(p)


def place_at_spawn(task_layer, sim):
    a = task_layer.arrays
    place(sim, a.spawn_robot.numpy()[:, :2], a.spawn_box.numpy())


def unit_square(x0=0.0, y0=0.0, size=1.0):
    return np.array([[x0, y0], [x0 + size, y0], [x0 + size, y0 + size], [x0, y0 + size]])


# ------------------------------------------------------------------------------ curriculum
def curriculum(**kw):
    z, m = wp.zeros(1, dtype=float, device=DEV), wp.zeros(2, dtype=float, device=DEV)
    return Curriculum(CorridorConfig(**kw), z, m), z, m


def test_curriculum_hand_sequence():
    c, z, m = curriculum(curriculum_momentum=0.9)
    # level 0: zeta 0.4, margin (0.4, 0.6)
    assert c.level == 0 and abs(z.numpy()[0] - 0.4) < TOL
    np.testing.assert_allclose(m.numpy(), [0.4, 0.6], atol=TOL)
    # first share initialises the average: s = 0.25 -> thresholds (0.2, 0.3): level 1
    assert c.update(0.25) == 1
    assert abs(z.numpy()[0] - 0.25) < TOL
    np.testing.assert_allclose(m.numpy(), [0.3, 0.6], atol=TOL)
    # s = 0.9 * 0.25 + 0.1 * 0.0 = 0.225: target level 1, level stays 1
    assert c.update(0.0) == 1 and abs(c.share_ema - 0.225) < 1e-12
    # s = 0.9 * 0.225 + 0.1 * 1.0 = 0.3025 >= 0.3: level 2 (zeta 0, margin (0.2, 0.6))
    assert c.update(1.0) == 2
    assert abs(z.numpy()[0]) < TOL
    np.testing.assert_allclose(m.numpy(), [0.2, 0.6], atol=TOL)
    # annealing only moves up: s = 0.9 * 0.3025 = 0.27225 (band of level 1), level stays 2
    assert c.update(0.0) == 2
    # no finished episode: nothing changes
    ema = c.share_ema
    assert c.update(None) == 2 and c.update(float("nan")) == 2 and c.share_ema == ema


def test_curriculum_off_bad_input_and_state():
    c, z, _ = curriculum(curriculum=False)
    assert c.level == 2 and abs(z.numpy()[0]) < TOL  # the last level, fixed
    assert c.update(0.0) == 2
    c, z, m = curriculum()
    with pytest.raises(ValueError, match=r"share = 1.5 .*\[0, 1\]"):
        c.update(1.5)
    with pytest.raises(ValueError, match="level = 3"):
        c.set_level(3)
    c.update(0.35)
    state = c.state_dict()
    c2, z2, m2 = curriculum()
    c2.load_state_dict(state)
    assert c2.level == c.level == 2 and c2.share_ema == c.share_ema
    np.testing.assert_array_equal(z2.numpy(), z.numpy())
    np.testing.assert_array_equal(m2.numpy(), m.numpy())


def test_curriculum_record_and_step():
    c, _, _ = curriculum()
    # episodes: r1 sums (50, 10) over (100, 100) steps -> shares 0.5, 0.1; env 2 not done
    c.record(torch.tensor([50.0, 10.0, 99.0]), torch.tensor([100, 100, 100]),
             torch.tensor([True, True, False]))
    # second step: env 0 done with share 30 / 50 = 0.6
    c.record(torch.tensor([30.0, 0.0, 0.0]), torch.tensor([50, 1, 1]),
             torch.tensor([True, False, False]))
    # mean share (0.5 + 0.1 + 0.6) / 3 = 0.4 -> level 2
    assert c.step() == 2 and abs(c.share_ema - 0.4) < 1e-6
    # nothing recorded: no change
    assert c.step() == 2 and abs(c.share_ema - 0.4) < 1e-6


# ------------------------------------------------------------------------------ training reset
def test_training_reset_builds_corridor_around_robot_box_subgoal():
    tl, sim = layer()
    tl.sample_spawn(mask(1, 1, 1, 1), sim)
    place_at_spawn(tl, sim)
    tl.on_reset(sim, mask(1, 1, 1, 1))
    tl.observe(sim)
    v = tl.torch_views()
    assert torch.all(v["robot_inside"] == 1) and torch.all(v["box_inside"] == 1)
    assert torch.all(v["seq_index"] == 0) and torch.all(v["seq_len"] == 1)
    # the local goal lies inside its corridor and on the box -> final goal segment, alpha in
    # [0.5 - 0.4, 1] at curriculum level 0
    assert torch.all(v["edge_dist"][:, 2].max(dim=1).values <= TOL)
    box, g, lg = tl.arrays.spawn_box.numpy(), v["final_goal"].numpy(), v["local_goal"].numpy()
    alpha = np.einsum("ij,ij->i", lg - box, g - box) / np.einsum("ij,ij->i", g - box, g - box)
    assert np.all(alpha >= 0.1 - TOL) and np.all(alpha <= 1 + TOL)
    np.testing.assert_allclose(lg, box + alpha[:, None] * (g - box), atol=TOL)
    # the curriculum state travels with the layer's state dict
    tl.update_curriculum(0.5)
    tl2, _ = layer()
    tl2.load_state_dict(tl.state_dict())
    assert tl2.curriculum.level == 2
    np.testing.assert_allclose(tl2.arrays.margin_range.numpy(), [0.2, 0.6], atol=TOL)


def test_sample_spawn_without_sim_uses_last_counter():
    tl, sim = layer()
    sim.rng_counter.assign(np.array([5], np.int32))
    tl.sample_spawn(mask(1, 1, 1, 1), sim)
    first = tl.arrays.spawn_box.numpy().copy()
    tl.sample_spawn(mask(1, 1, 1, 1))  # same counter (5): same draws
    np.testing.assert_array_equal(tl.arrays.spawn_box.numpy(), first)
    sim.rng_counter.assign(np.array([6], np.int32))
    tl.sample_spawn(mask(1, 1, 1, 1))  # the counter array is shared: new draws
    assert not np.allclose(tl.arrays.spawn_box.numpy(), first)


# ------------------------------------------------------------------------------ set_task
def test_set_task_validation_messages():
    tl, _ = layer()
    sq = unit_square()
    good = np.stack([sq, sq])
    goal = np.array([[0.5, 0.5], [0.5, 0.5]])
    with pytest.raises(ValueError, match=r"env 3\), corridor 0: vertices are clockwise"):
        tl.set_task([0, 3], np.stack([sq, sq[::-1]]), goal)
    with pytest.raises(ValueError, match="env 2.*zero area"):
        tl.set_task([2], np.array([[[0, 0], [1, 0], [2, 0], [3, 0]]]), goal[:1])
    with pytest.raises(ValueError, match="env 1.*not convex.*vertex 2"):
        # (0,0) (2,0) (1,0.5) (1,2): a right turn at vertex 2
        tl.set_task([1], np.array([[[0, 0], [2, 0], [1, 0.5], [1, 2]]]), goal[:1])
    with pytest.raises(ValueError, match="edge 1 .*zero length"):
        tl.set_task([1], np.array([[[0, 0], [1, 0], [1, 0], [0, 1]]]), goal[:1])
    with pytest.raises(ValueError, match=r"corridor_vertices must have shape \(2, 4, 2\)"):
        tl.set_task([0, 1], good[:, :3], goal)
    with pytest.raises(ValueError, match=r"env_ids must lie in the allowed range \[0, 3\]"):
        tl.set_task([0, 4], good, goal)
    with pytest.raises(ValueError, match="distinct"):
        tl.set_task([1, 1], good, goal)
    with pytest.raises(ValueError, match=r"S = 5 corridors .*\[1, 4\]"):
        tl.set_task([0], np.stack([sq] * 5)[None], goal[:1], np.zeros((1, 5, 2)))
    with pytest.raises(ValueError, match="needs local_goals"):
        tl.set_task([0], np.stack([sq] * 2)[None], goal[:1])
    with pytest.raises(ValueError, match=r"local_goals\[0, -1\] \(env 2\) must equal goal"):
        tl.set_task([2], np.stack([sq] * 2)[None], goal[:1], np.zeros((1, 2, 2)))
    with pytest.raises(ValueError, match="goal must be finite"):
        tl.set_task([0], sq[None], np.array([[np.nan, 0.0]]))
    with pytest.raises(ValueError, match=r"robot_pose must have shape \(1, 3\)"):
        tl.set_task([0], sq[None], goal[:1], robot_pose=np.zeros((1, 2)))
    # nothing was written by the failed calls
    assert tl.torch_views()["external"].sum() == 0


def test_set_task_sequence_replay_and_clear():
    tl, sim = layer()
    # env 2: a sequence of 2 corridors (torch input), env 1: one corridor (numpy input)
    seq = torch.tensor(np.stack([unit_square(0, 0, 2), unit_square(2, 0, 2)])[None],
                       dtype=torch.float32)
    tl.set_task(torch.tensor([2]), seq, torch.tensor([[3.0, 1.0]]),
                local_goals=torch.tensor([[[1.8, 1.0], [3.0, 1.0]]]),
                robot_pose=torch.tensor([[0.5, 1.0, 0.3]]), box_pos=torch.tensor([[1.0, 1.0]]))
    tl.set_task([1], unit_square(-1, -1, 2)[None], np.array([[0.5, 0.0]]))
    v = tl.torch_views()
    np.testing.assert_array_equal(v["external"].numpy(), [0, 1, 1, 0])
    np.testing.assert_array_equal(v["seq_len"].numpy(), [1, 1, 2, 1])
    np.testing.assert_allclose(v["corridor"][2].numpy(), unit_square(0, 0, 2), atol=TOL)
    np.testing.assert_allclose(v["local_goal"][1].numpy(), [0.5, 0.0], atol=TOL)  # = goal
    np.testing.assert_allclose(v["spawn_robot"][2].numpy(), [0.5, 1.0, 0.3], atol=TOL)
    # a reset resamples training envs but replays the external spawn and task
    before = v["spawn_robot"].clone()
    tl.sample_spawn(mask(1, 1, 1, 1), sim)
    np.testing.assert_array_equal(v["spawn_robot"][1:3].numpy(), before[1:3].numpy())
    assert not torch.allclose(v["spawn_robot"][0], before[0])
    place_at_spawn(tl, sim)
    tl.on_reset(sim, mask(1, 1, 1, 1))
    tl.observe(sim)
    np.testing.assert_allclose(v["local_goal"][2].numpy(), [1.8, 1.0], atol=TOL)
    # robot (0.5, 1) in the square [0,2]^2: distances to edges 0..3 = -1, -1.5, -1, -0.5
    np.testing.assert_allclose(v["edge_dist"][2, 0].numpy(), [-1.0, -1.5, -1.0, -0.5], atol=TOL)
    # clear_task: back to training sampling at the next reset
    tl.clear_task([2])
    tl.sample_spawn(mask(0, 0, 1, 0), sim)
    assert not torch.allclose(v["spawn_robot"][2], before[2])
    assert v["external"][2] == 0 and v["seq_len"][2] == 1


def test_torch_views_share_memory():
    tl, _ = layer()
    v = tl.torch_views()
    shapes = {"corridor": (N, 4, 2), "local_goal": (N, 2), "final_goal": (N, 2),
              "robot_inside": (N,), "box_inside": (N,), "seq_index": (N,), "seq_len": (N,),
              "goal_reached": (N,), "final_reached": (N,), "edge_dist": (N, 3, 4)}
    for k, s in shapes.items():
        assert tuple(v[k].shape) == s, k
    tl.set_task([3], unit_square()[None], np.array([[0.25, 0.75]]))
    np.testing.assert_allclose(v["final_goal"][3].numpy(), [0.25, 0.75], atol=TOL)
    assert len(EPISODE_SUM_NAMES) == v["episode_sums"].shape[1]


def test_bad_constructor_arguments():
    with pytest.raises(ValueError, match="num_envs"):
        TaskLayer(SimConfig(), 0, DEV)
    with pytest.raises(ValueError, match=r"seed = -1 .*\[0, 2\*\*31\)"):
        TaskLayer(SimConfig(), 2, DEV, seed=-1)


# ------------------------------------------------------------------------------ episode sums
def test_episode_sums_accumulate_and_clear():
    tl, sim = layer(2)
    a = tl.arrays
    rng = np.random.default_rng(0)
    r1 = REWARD_NAMES.index("r1_nav_obj")
    scales = np.array(tl.cfg.reward.scales())
    dt = tl.cfg.policy_dt
    ref = np.zeros((2, len(EPISODE_SUM_NAMES)))
    for step, (r_in, b_in) in enumerate([((1, 1), (1, 0)), ((0, 1), (1, 1))]):
        terms = rng.uniform(-1, 1, (2, len(REWARD_NAMES))).astype(np.float32)
        costs = rng.uniform(0, 2, (2, len(COST_NAMES))).astype(np.float32)
        a.reward_terms.assign(terms)
        a.cost_terms.assign(costs)
        a.robot_inside.assign(np.array(r_in, np.float32))
        a.box_inside.assign(np.array(b_in, np.float32))
        tl.accumulate_episode_sums()
        ref[:, :len(REWARD_NAMES)] += scales * terms * dt
        ref[:, len(REWARD_NAMES):-2] += costs
        ref[:, -2] += terms[:, r1]
        ref[:, -1] += 1 - np.array(r_in) * np.array(b_in)
    np.testing.assert_allclose(a.episode_sums.numpy(), ref, atol=TOL)
    # hand check of the 'outside' column: env 0 steps (in, in), (out, in) -> 1;
    # env 1 steps (in, out), (in, in) -> 1
    np.testing.assert_array_equal(a.episode_sums.numpy()[:, -1], [1, 1])
    place(sim, np.zeros((2, 2)), np.ones((2, 2)))
    tl.on_reset(sim, mask(0, 1))
    np.testing.assert_allclose(a.episode_sums.numpy()[0], ref[0], atol=TOL)
    assert np.all(a.episode_sums.numpy()[1] == 0)


# ------------------------------------------------------------------------------ the full step
def full_step(tl, sim, done_mask=None):
    """One task-layer step as Sim.step calls it (the physics held still)."""
    tl.compute(sim)
    if done_mask is not None:
        tl.sample_spawn(done_mask)
        tl.on_reset(sim, done_mask)
    tl.resample(sim)
    tl.observe(sim)


def test_step_costs_inside_outside_and_sequence_switch():
    tl, sim = layer(3)
    sim.joint_upper.assign(np.full(12, 3.0, np.float32))   # joints well inside their limits
    sim.joint_lower.assign(np.full(12, -3.0, np.float32))
    sim.joint_vel_limit.assign(np.full(12, 30.0, np.float32))
    sim.joint_torque_limit.assign(np.full(12, 30.0, np.float32))
    seq = np.stack([unit_square(0, 0, 2), unit_square(2, 0, 2)])
    tl.set_task([0, 1, 2], np.stack([seq] * 3), np.tile([[3.5, 1.0]], (3, 1)),
                local_goals=np.tile([[[1.8, 1.0], [3.5, 1.0]]], (3, 1, 1)))
    tl.on_reset(sim, mask(1, 1, 1))
    # env 0: robot and box inside; env 1: robot outside (y = -0.5); env 2: box outside (x = -1)
    # and the robot exactly on edge 0 (y = 0): inside
    place(sim, [[0.5, 1.0], [0.5, -0.5], [0.5, 0.0]], [[1.0, 1.0], [1.0, 1.0], [-1.0, 1.0]])
    full_step(tl, sim)
    v = tl.torch_views()
    c = tl.arrays.cost_terms.numpy()
    np.testing.assert_array_equal(v["robot_inside"].numpy(), [1, 0, 1])
    np.testing.assert_array_equal(v["box_inside"].numpy(), [1, 1, 0])
    np.testing.assert_allclose(c[:, COST_NAMES.index("safe_corridor")], [0, 1, 0], atol=TOL)
    # box cost carries its Table VII scale 2.0
    np.testing.assert_allclose(c[:, COST_NAMES.index("box_safe_corridor")], [0, 0, 2], atol=TOL)
    np.testing.assert_array_equal(tl.arrays.episode_sums.numpy()[:, -1], [0, 1, 1])
    # env 0's box reaches local goal 0 (1.8, 1.0) within 0.25: the next corridor becomes active
    place(sim, [[0.5, 1.0]] * 3, [[1.7, 1.0], [1.0, 1.0], [1.0, 1.0]])
    full_step(tl, sim)
    np.testing.assert_array_equal(v["goal_reached"].numpy(), [1, 0, 0])
    np.testing.assert_array_equal(v["seq_index"].numpy(), [1, 0, 0])
    np.testing.assert_allclose(v["corridor"][0].numpy(), unit_square(2, 0, 2), atol=TOL)
    np.testing.assert_allclose(v["local_goal"][0].numpy(), [3.5, 1.0], atol=TOL)
    # observe() recomputed the geometry for the new corridor: robot (0.5, 1) is 1.5 m behind its
    # rear edge x = 2 (edge 3, normal (-1, 0)): d_3 = (0.5 - 2) * -1 = 1.5 -> outside
    assert abs(v["edge_dist"][0, 0, 3].item() - 1.5) < TOL and v["robot_inside"][0] == 0
    # actor history: a reset clears the rows of the reset envs only
    h = tl.arrays.actor_obs.numpy()
    assert np.abs(h).sum(axis=1).min() > 0
    full_step(tl, sim, done_mask=mask(0, 0, 1))
    frame = len(tl.arrays.actor_frame.numpy()[0])
    h = tl.arrays.actor_obs.numpy()
    assert np.all(h[2, :-frame] == 0) and np.abs(h[2, -frame:]).sum() > 0
    assert np.abs(h[0, :-frame]).sum() > 0


@pytest.mark.parametrize("corridor_obs", [True, False])
def test_corridor_vertices_reach_the_actor_frame(corridor_obs):
    from corridorpush.config import ACTOR_TERMS, ObservationConfig

    tl, sim = layer(1, obs=ObservationConfig(noise=False, corridor_obs=corridor_obs))
    tl.set_task([0], unit_square(0, 0, 2)[None], np.array([[1.5, 1.0]]))
    place(sim, [[0.5, 1.0]], [[1.0, 1.0]])
    tl.on_reset(sim, mask(1))
    tl.observe(sim)
    off = sum(d for name, d, _, _ in ACTOR_TERMS[:-1])
    got = tl.arrays.actor_frame.numpy()[0, off:off + 8]
    # identity orientation: heading frame = world; vertices minus robot (0.5, 1.0)
    ref = (unit_square(0, 0, 2) - [0.5, 1.0]).ravel() if corridor_obs else np.zeros(8)
    np.testing.assert_allclose(got, ref, atol=TOL)
    assert math.isclose(tl.arrays.margin_range.numpy()[0], 0.4, abs_tol=TOL)
