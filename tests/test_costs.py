"""kernels/costs.py against the NumPy reference and hand-worked costs."""

import dataclasses
import math

import numpy as np
import pytest

import reference_task as ref
from corridorpush.config import COST_NAMES, SimConfig
from corridorpush.kernels import costs

TOL = 1e-6
"""Absolute tolerance (the costs are counts times float32 scales)."""

DEVICES = ref.devices()
K = {n: k for k, n in enumerate(COST_NAMES)}


def _run(x, cfg, device="cpu"):
    sim, task = ref.to_warp(x, cfg, device)
    costs.launch_costs(cfg, sim, task)
    return task.cost_terms.numpy()


@pytest.mark.parametrize("device", DEVICES)
@pytest.mark.parametrize("targets", [(0.9, 1.0, 1.0), (0.6, 0.5, 0.8)])
def test_matches_reference(device, targets):
    cfg = SimConfig(num_envs=8)
    cfg.cost = dataclasses.replace(cfg.cost, pos_limit_target=targets[0],
                                   vel_limit_target=targets[1], torque_limit_target=targets[2])
    x = ref.random_inputs(48, seed=31)
    got = _run(x, cfg, device)
    np.testing.assert_allclose(got, ref.cost_terms(x, cfg), atol=TOL)
    assert got[:, K["safe_corridor"]].any() and not got[:, K["safe_corridor"]].all()


def test_corridor_costs_inside_outside_and_on_edge():
    x = ref.neutral_inputs(4)
    # corridor: 4 m x 2 m rectangle centred at (1, 1), rotated by 30 deg
    x["corridor"][:] = ref.rect_corridor([1.0, 1.0], math.radians(30), 2.0, 1.0)
    c, s = math.cos(math.radians(30)), math.sin(math.radians(30))
    local = lambda u, v: (1 + c * u - s * v, 1 + s * u + c * v)  # noqa: E731 (corridor frame)
    x["base_pos"][0, :2], x["box_pos"][0, :2] = local(1.5, 0.5), local(-1.0, -0.5)  # both in
    x["base_pos"][1, :2], x["box_pos"][1, :2] = local(2.3, 0.0), local(0.0, 0.0)    # robot out
    x["base_pos"][2, :2], x["box_pos"][2, :2] = local(0.0, 0.0), local(0.0, 1.2)    # box out
    # env 3: axis-aligned [0, 2] x [0, 1]; robot exactly on the x = 2 edge, box on a vertex
    x["corridor"][3] = [[0, 0], [2, 0], [2, 1], [0, 1]]
    x["base_pos"][3, :2], x["box_pos"][3, :2] = (2.0, 0.5), (0.0, 1.0)
    ref.set_geometry(x)
    got = _run(x, SimConfig(num_envs=4))
    # c_safe_corridor = 1 * I(robot out), c_box = 2 * I(box out) (Table VII scales 1, 2)
    np.testing.assert_allclose(got[:, K["safe_corridor"]], [0, 1, 0, 0], atol=TOL)
    np.testing.assert_allclose(got[:, K["box_safe_corridor"]], [0, 0, 2, 0], atol=TOL)


@pytest.mark.parametrize("device", DEVICES)
def test_corridor_buffer_counts_points_near_an_edge(device):
    """cost.corridor_buffer b: a point inside but closer than b to an edge costs; one farther
    in does not; outside costs as before; the evaluation's inside flags are not touched."""
    x = ref.neutral_inputs(4)
    x["corridor"][:] = [[0, 0], [2, 0], [2, 1], [0, 1]]      # [0, 2] x [0, 1]
    x["base_pos"][:, :2] = [(1.0, 0.5), (1.96, 0.5), (2.1, 0.5), (1.0, 0.5)]
    x["box_pos"][:, :2] = [(1.0, 0.5), (1.0, 0.5), (1.0, 0.5), (0.5, 0.03)]
    ref.set_geometry(x)
    inside = x["robot_inside"].copy(), x["box_inside"].copy()
    cfg = SimConfig(num_envs=4)
    cfg.cost = dataclasses.replace(cfg.cost, corridor_buffer=0.05)
    got = _run(x, cfg, device)
    # env 0 well inside; env 1 robot 4 cm from x = 2; env 2 robot outside; env 3 box 3 cm from y = 0
    np.testing.assert_allclose(got[:, K["safe_corridor"]], [0, 1, 1, 0], atol=TOL)
    np.testing.assert_allclose(got[:, K["box_safe_corridor"]], [0, 0, 0, 2], atol=TOL)
    np.testing.assert_allclose(got, ref.cost_terms(x, cfg), atol=TOL)
    np.testing.assert_array_equal(x["robot_inside"], inside[0])
    np.testing.assert_array_equal(x["box_inside"], inside[1])
    # a 3 cm buffer: env 1 (4 cm) is free, env 3 (3 cm, on the boundary of the buffer) still is
    cfg.cost = dataclasses.replace(cfg.cost, corridor_buffer=0.03)
    got = _run(x, cfg, device)
    np.testing.assert_allclose(got[:, K["safe_corridor"]], [0, 0, 1, 0], atol=TOL)
    np.testing.assert_allclose(got[:, K["box_safe_corridor"]], [0, 0, 0, 0], atol=1e-5)
    # buffer 0 is the paper's cost
    got = _run(x, SimConfig(num_envs=4), device)
    np.testing.assert_allclose(got[:, K["safe_corridor"]], [0, 0, 1, 0], atol=TOL)
    with pytest.raises(ValueError, match=r"cost.corridor_buffer .*\[0.0, 0.15\]"):
        dataclasses.replace(cfg.cost, corridor_buffer=0.2).validate()


def test_joint_limit_costs_hand_worked():
    x = ref.neutral_inputs(1)
    # joints 0-3 limits [-1, 1]: mid 0, half 1, soft range [-0.9, 0.9]
    x["joint_pos"][0, :4] = (0.95, -0.95, 0.85, -0.85)  # 2 outside
    # joints 4-5 limits [0.5, 2.5]: mid 1.5, half 1, soft range [0.6, 2.4]
    x["joint_lower"][4:6], x["joint_upper"][4:6] = 0.5, 2.5
    x["joint_pos"][0, 4:6] = (0.55, 2.35)              # 1 outside (0.55 < 0.6)
    x["joint_pos"][0, 6:] = 0.0
    # velocity limit 30 rad/s, target 1: |31|, |-31| over, 29 under -> 2 * scale 0.1 = 0.2
    x["joint_vel"][0, :3] = (31.0, -31.0, 29.0)
    # torque limit 23.7 N m, target 1: 24 over, -23 under -> 1 * scale 1
    x["joint_torque"][0, :2] = (24.0, -23.0)
    got = _run(x, SimConfig(num_envs=1))[0]
    np.testing.assert_allclose(got, [0.0, 0.0, 3.0, 0.2, 1.0], atol=TOL)
    # velocity target 0.5: limit 15 rad/s -> 31, -31, 29 all over: 3 * 0.1
    cfg = SimConfig(num_envs=1)
    cfg.cost = dataclasses.replace(cfg.cost, vel_limit_target=0.5)
    assert _run(x, cfg)[0, K["vel_limit"]] == pytest.approx(0.3, abs=TOL)


def test_bad_input_raises():
    cfg = SimConfig(num_envs=2)
    sim, task = ref.to_warp(ref.random_inputs(2), cfg, "cpu")
    bad = dataclasses.replace(cfg, cost=dataclasses.replace(cfg.cost, pos_limit_target=0.0))
    with pytest.raises(ValueError, match="cost.pos_limit_target"):
        costs.launch_costs(bad, sim, task)
    task.cost_terms = task.cost_terms[:, :3]
    with pytest.raises(ValueError, match="cost_terms"):
        costs.launch_costs(cfg, sim, task)


def test_fall_cost_added_to_the_corridor_costs_of_fallen_envs_only():
    """A fall (terminated, not diverged) adds fall_cost x scale to the two corridor costs; a
    time-out, a diverged env and a running env get nothing; fall_cost 0 turns it off."""
    cfg = SimConfig(num_envs=4)
    x = ref.neutral_inputs(4)
    sim, task = ref.to_warp(x, cfg, "cpu")
    costs.launch_costs(cfg, sim, task)
    before = task.cost_terms.numpy().copy()
    # env 0 fell, env 1 timed out (not terminated), env 2 diverged, env 3 runs on
    task.terminated.assign(np.array([1, 0, 1, 0], np.int32))
    task.time_out.assign(np.array([0, 1, 0, 0], np.int32))
    task.diverged.assign(np.array([0, 0, 1, 0], np.int32))
    costs.launch_fall_cost(cfg, sim, task)
    got = task.cost_terms.numpy()
    add = np.zeros_like(before)
    add[0, K["safe_corridor"]] = 1.0 * cfg.cost.fall_cost          # Table VII scale 1
    add[0, K["box_safe_corridor"]] = 2.0 * cfg.cost.fall_cost      # Table VII scale 2
    np.testing.assert_allclose(got, before + add, atol=TOL)
    off = dataclasses.replace(cfg, cost=dataclasses.replace(cfg.cost, fall_cost=0.0))
    costs.launch_costs(off, sim, task)
    costs.launch_fall_cost(off, sim, task)
    np.testing.assert_allclose(task.cost_terms.numpy(), before, atol=TOL)
    bad = dataclasses.replace(cfg.cost, fall_cost=-1.0)
    with pytest.raises(ValueError, match="cost.fall_cost"):
        bad.validate()
