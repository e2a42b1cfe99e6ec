"""kernels/rewards.py against the NumPy reference and hand-worked terms."""

import dataclasses
import math

import numpy as np
import pytest

import reference_task as ref
from corridorpush.config import REWARD_NAMES, SimConfig, noa
from corridorpush.kernels import rewards

TOL = 2e-5
"""Absolute and relative tolerance of float32 kernels against the float64 reference."""

DEVICES = ref.devices()
K = {n: k for k, n in enumerate(REWARD_NAMES)}
E2 = math.exp(-2.0)


def _run(x, cfg, device="cpu"):
    sim, task = ref.to_warp(x, cfg, device)
    rewards.launch_rewards(cfg, sim, task)
    return task.reward_terms.numpy(), task.reward.numpy()


@pytest.mark.parametrize("device", DEVICES)
@pytest.mark.parametrize("preset", ["full", "noa", "only_positive", "goal_hold"])
def test_matches_reference(device, preset):
    cfg = noa(num_envs=8) if preset == "noa" else SimConfig(num_envs=8)
    if preset == "goal_hold":
        cfg.reward.goal_hold_radius = 0.5                # the coincident goals and a few more
    if preset == "only_positive":
        cfg.reward.only_positive = True
        cfg.reward.action_rate = 0.5                     # push some totals below zero
    x = ref.random_inputs(48, seed=21)
    terms, total = _run(x, cfg, device)
    t = ref.reward_terms(x, cfg)
    np.testing.assert_allclose(terms, np.stack([t[n] for n in REWARD_NAMES], 1), rtol=TOL, atol=TOL)
    np.testing.assert_allclose(total, ref.reward_total(t, cfg), rtol=TOL, atol=TOL)
    if preset == "only_positive":
        assert (total >= 0).all() and (total == 0).any()


def test_navigation_hand_worked():
    x = ref.neutral_inputs(4)
    # env 0: box (0,0), goal (3,4): g-o = (3,4), |.| = 5, unit (0.6, 0.8); robot (-1,0) facing +x
    x["box_pos"][0, :2], x["local_goal"][0], x["base_pos"][0, :2] = (0, 0), (3, 4), (-1, 0)
    x["box_lin_vel"][0] = (0.6, 0.8, 0.0)               # along g-o: cos 1
    # env 1: box already at the goal (2,2), robot (0,2); both move along +x at 0.5 m/s
    x["box_pos"][1, :2], x["local_goal"][1], x["base_pos"][1, :2] = (2, 2), (2, 2), (0, 2)
    x["box_lin_vel"][1] = (0.5, 0, 0)
    x["base_lin_vel"][1] = (0.5, 0, 0)
    # env 2: box speed 0.049 < min_speed 0.05 (no direction); robot 0.051 along +x (counts);
    # box (1, 0), goal (2, 0): g - o = (1, 0)
    x["box_lin_vel"][2] = (0.049, 0, 0)
    x["base_lin_vel"][2] = (0.051, 0, 0)
    # env 3: robot pitched -90 deg (x-axis straight up): phi has no planar direction
    x["base_quat"][3] = ref.quat_axis_angle([0, 1, 0], -math.pi / 2)
    x["box_lin_vel"][3] = (0.3, 0.4, 0)
    x["base_lin_vel"][3] = (0.3, 0.0, 0)
    terms, _ = _run(x, SimConfig(num_envs=4))
    r = lambda e, n: terms[e, K[n]]  # noqa: E731
    t = 1e-5
    # env 0
    assert r(0, "r1_nav_obj") == pytest.approx(math.exp(-5), abs=t)        # exp(-|(3,4)|)
    assert r(0, "r2_motion_obj") == pytest.approx(1.0, abs=t)              # exp(2*1 - 2)
    assert r(0, "r3_nav_robot") == pytest.approx(math.exp(-1), abs=t)      # |(1,0)| = 1
    assert r(0, "r4_motion_robot") == pytest.approx(0.0, abs=t)            # v_r = 0: gated off
    assert r(0, "r5_motion1") == pytest.approx(math.exp(-1.2), abs=t)      # |(1,0).(.6,.8)|=.6
    assert r(0, "r6_motion2") == pytest.approx(0.0, abs=t)                 # v_r = 0: gated off
    assert r(0, "r7_motion3") == pytest.approx(0.0, abs=t)                 # v_r = 0: gated off
    assert r(0, "r8_pos1") == pytest.approx(math.exp(-1.2), abs=t)
    # r9: unit(g-r) = unit(4,4) = (.7071,.7071) . (.6,.8) = 0.98995 -> exp(-0.020101)
    assert r(0, "r9_pos2") == pytest.approx(math.exp(2 * 1.4 / math.sqrt(2) - 2), abs=t)
    assert r(0, "r10_pos3") == pytest.approx(math.exp(2 * 0.6 - 2), abs=t)  # (1,0).(.6,.8)
    assert r(0, "r11_pos4") == pytest.approx(math.exp(math.sqrt(2) - 2), abs=t)  # (1,0).(.71,.71)
    # env 1: g - o = 0 has no direction
    assert r(1, "r1_nav_obj") == pytest.approx(1.0, abs=t)
    for n in ("r2_motion_obj", "r4_motion_robot", "r9_pos2", "r10_pos3"):
        assert r(1, n) == pytest.approx(E2, abs=t), n
    assert r(1, "r8_pos1") == pytest.approx(1.0, abs=t)
    assert r(1, "r3_nav_robot") == pytest.approx(E2, abs=t)                # |(2,0)| = 2
    assert r(1, "r7_motion3") == pytest.approx(1.0, abs=t)                 # parallel velocities
    assert r(1, "r11_pos4") == pytest.approx(1.0, abs=t)                   # (1,0).(1,0)
    assert r(1, "r5_motion1") == pytest.approx(E2, abs=t)                  # phi || v_obj
    # env 2: box too slow -> its motion terms are gated to 0; robot fast enough -> cos 1
    assert r(2, "r2_motion_obj") == pytest.approx(0.0, abs=t)
    assert r(2, "r5_motion1") == pytest.approx(0.0, abs=t)
    assert r(2, "r7_motion3") == pytest.approx(0.0, abs=t)
    assert r(2, "r4_motion_robot") == pytest.approx(1.0, abs=t)            # (1,0) . (1,0) = 1
    assert r(2, "r6_motion2") == pytest.approx(E2, abs=t)                  # phi || v_r
    # env 3: phi undefined -> cos 0 -> exp(0) for r5, r6, r8; upward = cos(90 deg) = 0
    for n in ("r5_motion1", "r6_motion2", "r8_pos1"):
        assert r(3, n) == pytest.approx(1.0, abs=t), n
    assert r(3, "upward") == pytest.approx(0.0, abs=t)
    # r7: (.3,.4).(.3,0)/(.5*.3) = 0.6 -> exp(-0.8)
    assert r(3, "r7_motion3") == pytest.approx(math.exp(-0.8), abs=t)
    assert np.isfinite(terms).all()


def test_locomotion_hand_worked():
    x = ref.neutral_inputs(3)
    # env 0: FL foot force (3, 0, 1): |F_xy| = 3 > 2*1 and > 1 N -> stumble
    x["foot_contact_force"][0, 0] = (3.0, 0.0, 1.0)
    # env 1: (1.5, 0, 1): 1.5 < 2 -> no; (0.9, 0, 0.1): 0.9 > 0.2 but < 1 N -> no
    x["foot_contact_force"][1, 0] = (1.5, 0.0, 1.0)
    x["foot_contact_force"][1, 1] = (0.9, 0.0, 0.1)
    # env 2: RL foot (0, -2.5, -1): 2.5 > 2 |-1| -> stumble
    x["foot_contact_force"][2, 2] = (0.0, -2.5, -1.0)
    # env 0 contacts: FL thigh (0), RR calf (10), FR foot (5): collision -2, has_contact 1
    x["leg_contact"][0, [0, 10, 5]] = 1.0
    # env 0: base 0.4 over terrain 0.05, target 0.3: -(0.05)^2
    x["base_pos"][0, 2], x["terrain_height"][0] = 0.4, 0.05
    # actions: env0 a=1, a1=0, a2=0; env1 a=1, a1=.5, a2=0; env2 a=1, a1=0, a2=1
    x["actions"][:] = 1.0
    x["last_actions"][1] = 0.5
    x["last_last_actions"][2] = 1.0
    # env 1: pitched 60 deg: z_base . z_world = cos 60 = 0.5
    x["base_quat"][1] = ref.quat_axis_angle([0, 1, 0], math.pi / 3)
    # env 0 foot clearance (base z 0.4, target -0.22, i.e. feet 0.18 above ground level):
    #   FL swing at z 0.18: 0.18 - 0.4 + 0.22 = 0 -> 0
    #   FR in contact: ignored although far off
    #   RL swing at z 0.25: 0.07^2 * |(0.3, 0.4)| = 0.0049 * 0.5 = 0.00245
    #   RR swing at z 0.10, not moving: 0
    x["foot_pos"][0, :, 2] = (0.18, 0.9, 0.25, 0.10)
    x["foot_vel"][0, 0] = (1.0, 0.0, 0.0)
    x["foot_vel"][0, 1] = (5.0, 0.0, 0.0)
    x["foot_vel"][0, 2] = (0.3, 0.4, 5.0)                # vertical speed does not weigh
    terms, _ = _run(x, SimConfig(num_envs=3))
    r = lambda e, n: terms[e, K[n]]  # noqa: E731
    t = 1e-5
    assert [r(e, "stumble") for e in range(3)] == [-1.0, 0.0, -1.0]
    assert r(0, "collision") == -2.0 and r(0, "has_contact") == 1.0
    assert r(1, "collision") == 0.0 and r(1, "has_contact") == 0.0
    assert r(0, "base_height") == pytest.approx(-0.0025, abs=t)
    assert r(1, "base_height") == pytest.approx(-0.0025, abs=t)            # (0.35 - 0.3)^2
    assert [r(e, "action_rate") for e in range(3)] == pytest.approx([-12, -3, -12], abs=t)
    # (1 - 0 + 0)^2 * 12; (1 - 1 + 0) = 0; (1 - 0 + 1)^2 * 12 = 48
    assert [r(e, "action_smoothness") for e in range(3)] == pytest.approx([-12, 0, -48], abs=t)
    assert r(0, "upward") == pytest.approx(1.0, abs=t)
    assert r(1, "upward") == pytest.approx(0.5, abs=t)
    assert r(0, "foot_clearance") == pytest.approx(-0.00245, abs=t)
    assert r(1, "foot_clearance") == 0.0                                  # no foot moving


def test_weighted_sum_hand_worked():
    x = ref.neutral_inputs(1)
    x["box_pos"][0, :2] = x["local_goal"][0]             # r1 = exp(0) = 1
    x["actions"][:] = 1.0                                 # action_rate = -12
    cfg = SimConfig(num_envs=1)
    only = {n: 0.0 for n in REWARD_NAMES} | {"r1_nav_obj": 5.0, "action_rate": 0.01}
    cfg.reward = dataclasses.replace(cfg.reward, **only)
    # 0.02 s * (5 * 1 + 0.01 * -12) = 0.02 * 4.88 = 0.0976
    _, total = _run(x, cfg)
    assert total[0] == pytest.approx(0.0976, abs=1e-6)
    # 0.02 * (5 - 1 * 12) = -0.14, clipped to 0 with only_positive
    cfg.reward = dataclasses.replace(cfg.reward, action_rate=1.0)
    assert _run(x, cfg)[1][0] == pytest.approx(-0.14, abs=1e-6)
    cfg.reward = dataclasses.replace(cfg.reward, only_positive=True)
    assert _run(x, cfg)[1][0] == 0.0


def test_zero_velocities_give_no_nan():
    x = ref.neutral_inputs(2)
    x["box_pos"][:, :2] = x["local_goal"]
    x["base_pos"][:, :2] = x["local_goal"]               # every point coincident, nothing moves
    terms, total = _run(x, SimConfig(num_envs=2))
    assert np.isfinite(terms).all() and np.isfinite(total).all()


def test_goal_hold_radius():
    """Within reward.goal_hold_radius of its goal the box gives r8-r10 no direction: they take
    their aligned value 1 wherever the robot stands; outside it, and at radius 0, the paper's
    terms."""
    x = ref.neutral_inputs(3)
    # box 0.03 m from its goal (1, 0), robot beside the box (0.97, 0.5) facing +x: r9 and r10
    # are exp(2 cos - 2) of ~90 degrees, r8 exp(-2 |cos|) of ~0 degrees
    for e, d in enumerate((0.03, 0.03, 0.2)):
        x["local_goal"][e] = (1.0, 0.0)
        x["box_pos"][e, :2] = (1.0 - d, 0.0)
        x["base_pos"][e, :2] = (1.0 - d, 0.5)
    cols = [K["r8_pos1"], K["r9_pos2"], K["r10_pos3"]]
    paper, _ = _run(x, SimConfig(num_envs=3))
    assert (paper[:, cols] < 0.5).all()                  # the robot is where they pay little
    cfg = SimConfig(num_envs=3)
    cfg.reward.goal_hold_radius = 0.1
    held, _ = _run(x, cfg)
    np.testing.assert_allclose(held[:2, cols], 1.0)
    np.testing.assert_allclose(held[2], paper[2], atol=1e-6)      # 0.2 m: outside the radius
    others = [k for k in range(len(REWARD_NAMES)) if k not in cols]
    np.testing.assert_allclose(held[:, others], paper[:, others], atol=1e-6)
    for bad in (-0.01, 0.51):
        cfg.reward.goal_hold_radius = bad
        sim, task = ref.to_warp(x, cfg, "cpu")
        with pytest.raises(ValueError, match="reward.goal_hold_radius"):
            rewards.launch_rewards(cfg, sim, task)


def test_bad_input_raises():
    cfg = SimConfig(num_envs=2)
    sim, task = ref.to_warp(ref.random_inputs(2), cfg, "cpu")
    bad = dataclasses.replace(cfg, reward=dataclasses.replace(cfg.reward, min_speed=0.0))
    with pytest.raises(ValueError, match="reward.min_speed"):
        rewards.launch_rewards(bad, sim, task)
    task.reward_terms = task.reward_terms[:, :5]
    with pytest.raises(ValueError, match="reward_terms"):
        rewards.launch_rewards(cfg, sim, task)
