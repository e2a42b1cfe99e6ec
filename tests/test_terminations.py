"""kernels/terminations.py against the NumPy reference and hand-worked cases."""

import dataclasses
import math

import numpy as np
import pytest

import reference_task as ref
from corridorpush.config import SimConfig
from corridorpush.kernels import terminations

DEVICES = ref.devices()
FLAGS = ("terminated", "time_out", "done", "diverged")
TOL = 0
"""The flags are integers: they must match the reference exactly."""


def _run(x, cfg, device="cpu"):
    sim, task = ref.to_warp(x, cfg, device)
    terminations.launch_terminations(cfg, sim, task)
    return {k: getattr(task, k).numpy() for k in FLAGS}


@pytest.mark.parametrize("device", DEVICES)
@pytest.mark.parametrize("base_contact", [True, False])
def test_matches_reference(device, base_contact):
    cfg = SimConfig(num_envs=8, terminate_on_base_contact=base_contact)
    x = ref.random_inputs(64, seed=41)
    x["base_pos"][3, 1] = np.nan
    x["box_quat"][9, 2] = np.inf
    x["base_lin_vel"][17] = (40.0, 30.0, 5.0)          # |v| = 50.2 m/s > 50
    got = _run(x, cfg, device)
    want = ref.terminations(x, cfg)
    for k in FLAGS:
        np.testing.assert_allclose(got[k], want[k], atol=TOL, err_msg=k)
    assert 0 < got["terminated"].sum() < 64 and got["time_out"].any()


def test_hand_worked():
    x = ref.neutral_inputs(14)                          # upright, base 0.35 m over flat terrain
    x["base_pos"][1, 2] = 0.10                          # 0.10 < fall_height 0.15: fall
    x["base_pos"][2, 2], x["terrain_height"][2] = 0.30, 0.20  # 0.10 above the terrain: fall
    x["base_pos"][3, 2], x["terrain_height"][3] = 0.30, -0.20  # 0.50 above a dip: fine
    x["base_quat"][4] = ref.quat_axis_angle([1, 0, 0], 1.1)    # |roll| 1.1 > 1.0
    x["base_quat"][5] = ref.quat_axis_angle([0, 1, 0], 0.9)    # |pitch| 0.9 < 1.0: fine
    x["base_quat"][6] = ref.quat_axis_angle([0, 1, 0], -1.05)  # |pitch| 1.05 > 1.0
    x["base_contact"][7] = 2.0                          # > 1 N on the trunk
    x["episode_step"][8] = 1000                         # 20 s / 0.02 s = 1000 steps: time-out
    x["episode_step"][9], x["base_pos"][9, 2] = 1000, 0.1  # fall on the last step: no time-out
    x["box_pos"][10, 0] = np.nan                        # diverged box
    x["base_lin_vel"][11] = (60.0, 0.0, 0.0)            # 60 m/s > max_base_speed 50
    x["base_ang_vel"][12, 2] = np.inf
    # yaw 90 deg then roll 0.5: ZYX roll 0.5, pitch 0 -> fine (yaw is not mistaken for tilt)
    x["base_quat"][13] = ref.quat_mul(ref.quat_axis_angle([0, 0, 1], math.pi / 2)[None],
                                      ref.quat_axis_angle([1, 0, 0], 0.5)[None])[0]
    x["episode_step"][:8] = 999
    cfg = SimConfig(num_envs=14)
    assert cfg.max_episode_steps == 1000
    got = _run(x, cfg)
    #          env: 0  1  2  3  4  5  6  7  8  9 10 11 12 13
    term = np.array([0, 1, 1, 0, 1, 0, 1, 1, 0, 1, 1, 1, 1, 0])
    tout = np.array([0, 0, 0, 0, 0, 0, 0, 0, 1, 0, 0, 0, 0, 0])
    div = np.array([0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 1, 1, 1, 0])
    np.testing.assert_array_equal(got["terminated"], term)
    np.testing.assert_array_equal(got["time_out"], tout)
    np.testing.assert_array_equal(got["done"], term | tout)
    np.testing.assert_array_equal(got["diverged"], div)
    # base contact switched off: env 7 goes on
    off = _run(x, dataclasses.replace(cfg, terminate_on_base_contact=False))
    assert off["terminated"][7] == 0 and off["done"][7] == 0
    assert (np.delete(off["terminated"], 7) == np.delete(term, 7)).all()


def test_bad_input_raises():
    cfg = SimConfig(num_envs=2)
    sim, task = ref.to_warp(ref.random_inputs(2), cfg, "cpu")
    with pytest.raises(ValueError, match="sim.fall_tilt"):
        terminations.launch_terminations(dataclasses.replace(cfg, fall_tilt=0.0), sim, task)
    with pytest.raises(ValueError, match="sim.max_base_speed"):
        terminations.launch_terminations(dataclasses.replace(cfg, max_base_speed=-1.0), sim, task)
