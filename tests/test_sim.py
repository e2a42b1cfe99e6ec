"""The simulator core on CPU Warp: standing, pushing, resets, determinism, bad input.

Every Sim here has N = 4 envs (MuJoCo Warp recompiles a kernel for each new world count). The
Sim on terrain: tests/test_sim_terrain.py.
"""

from __future__ import annotations

import dataclasses
import math
import re
import subprocess
import sys

import numpy as np
import pytest
import torch
import warp as wp

import corridorpush as cp
from corridorpush.config import RandomizationConfig, SimConfig

N = 4


def quiet_cfg(**kw) -> SimConfig:
    """Flat ground, randomisation at nominal values, no pushes/forces, no curriculum."""
    cfg = SimConfig(**kw)
    cfg.terrain.kind = "flat"
    cfg.rand = RandomizationConfig.off()
    cfg.corridor.curriculum = False
    cfg.obs.noise = False
    return cfg


def make(cfg=None, **kw) -> cp.Sim:
    return cp.Sim(cfg or quiet_cfg(), num_envs=N, device="cpu", **kw)


def extremes(low: bool) -> RandomizationConfig:
    """Every static range of Table VIII collapsed to one end (pushes and forces off)."""
    r = RandomizationConfig()
    pick = (lambda rg: (rg[0], rg[0])) if low else (lambda rg: (rg[1], rg[1]))
    fields = ("box_size", "box_mass", "box_com", "body_mass_offset", "motor_strength", "friction",
              "gravity_shift", "motor_offset", "restitution", "body_com", "kp", "kd",
              "actuation_lag")
    r = dataclasses.replace(r, **{f: pick(getattr(r, f)) for f in fields})
    return dataclasses.replace(r, disturbance_force=(0.0, 0.0), push_velocity=(0.0, 0.0))


def base_height(sim) -> torch.Tensor:
    return (sim.state.base_pos[:, 2] - sim.state.terrain_height).clone()


@pytest.mark.parametrize("low", [True, False], ids=["low-extremes", "high-extremes"])
def test_stands_ten_seconds_at_randomisation_extremes(low):
    cfg = quiet_cfg()
    cfg.rand = extremes(low)
    sim = make(cfg)
    sim.reset()
    zero = torch.zeros(N, 12)
    for _ in range(50):  # settle for 1 s, then that is the standing height
        out = sim.step(zero)
    h0 = base_height(sim)
    hmin, hmax = h0.clone(), h0.clone()
    for _ in range(500):  # 10 s
        out = sim.step(zero)
        assert not out.done.any(), "no env may fall or reset while standing"
        h = base_height(sim)
        hmin, hmax = torch.minimum(hmin, h), torch.maximum(hmax, h)
    assert (hmax - h0).abs().max() < 0.05 and (hmin - h0).abs().max() < 0.05
    assert h0.min() > 0.22, f"standing height {h0}"
    # trunk upright: body z-axis . world z > 0.95 (quaternion xyzw)
    q = sim.state.base_quat
    zz = 1.0 - 2.0 * (q[:, 0] ** 2 + q[:, 1] ** 2)
    assert zz.min() > 0.95
    # feet carry the weight: vertical foot forces sum to about m g
    fz = sim.state.foot_contact_force[:, :, 2].sum(dim=1)
    assert (fz > 100.0).all()


def test_results_are_views_reused_every_step():
    sim = make()
    obs = sim.reset()
    zero = torch.zeros(N, 12)
    out1 = sim.step(zero)
    ptrs = {k: getattr(out1, k).data_ptr() for k in ("reward", "cost", "done", "time_out")}
    ptrs["actor"], ptrs["critic"] = out1.obs.actor.data_ptr(), out1.obs.critic.data_ptr()
    out2 = sim.step(zero)
    for k in ("reward", "cost", "done", "time_out"):
        assert getattr(out2, k).data_ptr() == ptrs[k]
    assert out2.obs.actor.data_ptr() == ptrs["actor"] == obs.actor.data_ptr()
    assert out2.obs.critic.data_ptr() == ptrs["critic"]
    # the views share memory with the Warp arrays themselves
    t = sim.task.arrays
    assert out2.reward.data_ptr() == t.reward.ptr
    assert out2.obs.actor.data_ptr() == t.actor_obs.ptr
    assert sim.state.base_pos.data_ptr() == sim.arrays.base_pos.ptr
    views = sim.state.as_dict()
    assert set(views) == set(sim.state.names()) and "foot_contact_force" in views
    assert all(v.data_ptr() == getattr(sim.arrays, k).ptr for k, v in views.items())
    assert sim.state.joint_pos.shape == (N, 12) and sim.state.foot_contact_force.shape == (N, 4, 3)
    assert out2.obs.actor.shape == (N, 690) and out2.obs.critic.shape == (N, 138)
    assert out2.cost.shape == (N, len(cp.COST_NAMES))
    assert set(out2.info["terms"]) == set(cp.REWARD_NAMES) | set(cp.COST_NAMES)
    # without curriculum the task trains at the last level, and info says so from the start
    last = len(sim.cfg.corridor.zeta_levels) - 1
    assert sim.task.curriculum.level == last
    assert int(out2.info["curriculum_level"][0]) == last



def test_numpy_gives_snapshots_or_views_as_asked():
    from corridorpush.env import host_arrays

    sim = make()
    sim.reset()
    snap, view, strict = sim.numpy(), sim.numpy(copy=None), sim.numpy(copy=False)
    assert set(snap) == set(view) >= {"base_pos", "joint_pos", "box_pos", "reward", "actor_obs"}
    for k in ("base_pos", "joint_pos", "actor_obs", "reward"):
        assert not np.shares_memory(snap[k], view[k])
        assert view[k].ctypes.data == strict[k].ctypes.data
    assert view["base_pos"].ctypes.data == sim.arrays.base_pos.ptr      # the Sim's own buffer
    before = snap["joint_pos"].copy()
    for _ in range(3):
        sim.step(torch.full((N, 12), 0.5))
    np.testing.assert_array_equal(snap["joint_pos"], before)             # a snapshot stays
    np.testing.assert_array_equal(view["joint_pos"], sim.state.joint_pos.numpy())
    assert not np.allclose(view["joint_pos"], before)                    # a view moved on
    for bad in (0, "yes", 1.0):
        with pytest.raises(ValueError, match="copy=.*allowed values True, False, None"):
            sim.numpy(copy=bad)
    off_host = {"base_pos": torch.empty(2, 3, device="meta")}           # no host view, as CUDA
    with pytest.raises(ValueError, match="copy=False: base_pos is on meta"):
        host_arrays(off_host, copy=False)

def _place_behind_box(sim, gap=0.55):
    """Robot at the origin facing +x, box ahead at ``gap`` + half its size, goal beyond."""
    half = 0.5 * sim.scene.params.box_size[:, 0]
    box = np.stack([gap + half, np.zeros(N)], axis=1)
    corridor = np.array([[-1.0, -1.5], [4.0, -1.5], [4.0, 1.5], [-1.0, 1.5]])
    sim.set_task(np.arange(N), np.repeat(corridor[None], N, 0), np.tile([3.5, 0.0], (N, 1)),
                 robot_pose=np.zeros((N, 3)), box_pos=box)
    return box


def test_robot_driven_into_box_moves_it_with_contact_force():
    sim = make()
    sim.reset()
    box0 = torch.as_tensor(_place_behind_box(sim), dtype=torch.float32)
    zero = torch.zeros(N, 12)
    qd = wp.to_torch(sim._s0.joint_qd).view(N, -1)
    max_force = torch.zeros(N)
    for _ in range(100):  # 2 s at a scripted base velocity of 1 m/s along +x
        qd[:, 0] = 1.0
        out = sim.step(zero)
        max_force = torch.maximum(max_force, out.info["robot_box_force"])
    moved = sim.state.box_pos[:, 0] - box0[:, 0]
    assert (moved > 0.1).all(), f"box displacement {moved}"
    assert (max_force > 1.0).all(), f"robot-box contact force {max_force}"


def test_reset_restores_the_initial_state():
    sim = make()
    sim.reset()
    _place_behind_box(sim, gap=1.0)
    init = {k: v.clone() for k, v in sim.state.as_dict().items()}
    actor0 = sim._result.obs.actor.clone()
    g = torch.Generator().manual_seed(0)
    for _ in range(40):
        sim.step(torch.rand(N, 12, generator=g) * 2 - 1)
    assert not torch.allclose(sim.state.joint_pos, init["joint_pos"], atol=1e-3)
    sim.reset_envs([1])
    for k in ("base_pos", "base_quat", "joint_pos", "box_pos", "box_quat"):
        torch.testing.assert_close(getattr(sim.state, k)[1], init[k][1], atol=1e-5, rtol=0)
    assert sim.state.base_lin_vel[1].abs().max() < 1e-6
    assert int(sim.state.episode_step[1]) == 0
    torch.testing.assert_close(sim._result.obs.actor[1], actor0[1], atol=1e-5, rtol=0)
    # the other envs were not touched by the reset
    assert not torch.allclose(sim.state.joint_pos[0], init["joint_pos"][0], atol=1e-3)
    # env ids are integers in range: a float, a bool or an out-of-range id is refused, not cast
    for bad, msg in (([1.5], "1-d array of integers, got shape (1,) dtype float64"),
                     ([True], "dtype bool"), ([[0, 1]], "shape (1, 2)"),
                     ([N], f"allowed range [0, {N - 1}]")):
        with pytest.raises(ValueError, match=re.escape(f"reset_envs: env_ids must ") + ".*"
                           + re.escape(msg)):
            sim.reset_envs(bad)
    with pytest.raises(ValueError, match=r"clear_task: env_ids must"):
        sim.clear_task([0.5])
    sim.reset_envs([])                                  # empty: nothing to reset
    sim.reset_envs(torch.tensor([1, 1]))                # repeats count once


def test_same_seed_same_trajectory():
    def run():
        cfg = SimConfig()
        cfg.terrain.kind = "mixed"
        sim = cp.Sim(cfg, num_envs=N, device="cpu", seed=3)
        sim.reset()
        g = torch.Generator().manual_seed(1)
        traj = []
        for _ in range(30):
            out = sim.step(torch.rand(N, 12, generator=g) * 2 - 1)
            traj.append(torch.cat([sim.state.base_pos, sim.state.box_pos, out.obs.actor[:, -69:]],
                                  dim=1).clone())
        return torch.stack(traj)

    a, b = run(), run()
    assert torch.equal(a, b)


def test_time_out_is_reported_apart_from_done():
    cfg = quiet_cfg(episode_length_s=0.2)  # 10 policy steps
    sim = make(cfg)
    sim.reset()
    zero = torch.zeros(N, 12)
    for i in range(1, 11):
        out = sim.step(zero)
        if i < 10:
            assert not out.done.any()
    assert out.done.all() and out.time_out.all() and not out.info["fall"].any()
    assert int(out.info["episode"]["count"]) == N
    out = sim.step(zero)  # new episodes run on
    assert not out.done.any()


def test_diverged_env_is_reset_alone():
    ref, sim = make(), make()
    for s in (ref, sim):
        s.reset()
    zero = torch.zeros(N, 12)
    for _ in range(5):
        ref.step(zero)
        sim.step(zero)
    wp.to_torch(sim._s0.joint_qd).view(N, -1)[2, 0] = float("nan")
    out = sim.step(zero)
    ref.step(zero)
    assert bool(out.done[2]) and int(out.info["diverged"][2]) == 1
    assert int(out.info["num_diverged"][0]) == 1
    others = [0, 1, 3]
    assert not out.done[others].any()
    torch.testing.assert_close(sim.state.base_pos[others], ref.state.base_pos[others])
    assert torch.isfinite(sim.state.base_pos).all() and torch.isfinite(out.obs.actor).all()
    for _ in range(5):  # the reset env runs on normally
        out = sim.step(zero)
    assert torch.isfinite(sim.state.base_pos).all() and not out.done.any()


def test_bad_actions_raise_naming_the_parameter():
    sim = make()
    sim.reset()
    with pytest.raises(ValueError, match=r"actions must have shape \(4, 12\)"):
        sim.step(torch.zeros(N, 11))
    with pytest.raises(ValueError, match="actions must be float32"):
        sim.step(torch.zeros(N, 12, dtype=torch.float64))
    with pytest.raises(ValueError, match="actions must be a torch.Tensor"):
        sim.step(np.zeros((N, 12), np.float32))
    bad = torch.zeros(N, 12)
    bad[1, 3] = float("nan")
    with pytest.raises(ValueError, match="NaN or inf"):
        sim.step(bad)
    bad[1, 3] = float("inf")
    with pytest.raises(ValueError, match="NaN or inf"):
        sim.step(bad)
    sim.step(torch.zeros(N, 12))  # still usable afterwards


def test_actions_with_autograd_history_leave_no_graph_in_the_sim():
    # sim.step(policy(obs)) outside torch.no_grad(): the action buffer must not join (and keep
    # alive, step after step) the policy's autograd graph
    sim = make()
    obs = sim.reset()
    net = torch.nn.Linear(obs.actor.shape[1], 12)
    for _ in range(3):
        obs = sim.step(0.01 * net(obs.actor)).obs
    assert not sim._action_in_t.requires_grad and sim._action_in_t.grad_fn is None
    assert not obs.actor.requires_grad and not sim._result.reward.requires_grad


def test_bad_construction_arguments():
    with pytest.raises(ValueError, match="num_envs"):
        cp.Sim(quiet_cfg(), num_envs=0, device="cpu")
    with pytest.raises(ValueError, match="device"):
        cp.Sim(quiet_cfg(), num_envs=N, device="tpu:7")
    sim = cp.Sim(quiet_cfg(), num_envs=1, device=torch.device("cpu"), seed=3)
    assert sim.device == torch.device("cpu")
    sim.reset()
    sim.step(torch.zeros(1, 12))
    assert repr(sim) == (f"Sim(num_envs=1, device='cpu', terrain='{sim.cfg.terrain.kind}', "
                         f"terrain_contacts='{sim.cfg.terrain_contacts}', seed=3, steps=1)")
    cfg = quiet_cfg()
    cfg.rand.kp = (44.0, 36.0)
    with pytest.raises(ValueError, match=r"rand.kp: min 44.0 > max 36.0"):
        cp.Sim(cfg, num_envs=N, device="cpu")
    cfg = quiet_cfg()
    cfg.terrain.kind = "lava"
    with pytest.raises(ValueError, match="terrain.kind"):
        cp.Sim(cfg, num_envs=N, device="cpu")
    for seed in (-1, 2**31, 1.5, True):
        with pytest.raises(ValueError, match=r"seed = .* allowed range \[0, 2\*\*31\)"):
            cp.Sim(quiet_cfg(), num_envs=N, device="cpu", seed=seed)


def test_import_corridorpush_dot_sim_binds_the_class():
    # notebooks write `import corridorpush.Sim`; it must give the class, keep `cp.Sim` the class and
    # leave `import corridorpush` light (no Warp) until the Sim is used
    code = ("import sys, corridorpush; assert 'warp' not in sys.modules\n"
            "import corridorpush.Sim\n"
            "import corridorpush.sim as m, importlib\n"
            "assert corridorpush.Sim is m.Sim is importlib.import_module('corridorpush.Sim')\n"
            "assert '__spec__' not in vars(m.Sim)\n"
            "import corridorpush.Sim as S; from corridorpush import Sim\n"
            "assert S is Sim is m.Sim\n"
            "importlib.reload(corridorpush)   # keeps one finder, and the import still works\n"
            "assert sum(type(f).__name__ == '_SimImport' for f in sys.meta_path) == 1\n"
            "del sys.modules['corridorpush.Sim']; import corridorpush.Sim as S2\n"
            "assert S2 is m.Sim; print('ok')\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert out.returncode == 0 and out.stdout.strip().endswith("ok"), out.stderr[-2000:]


def test_integer_config_fields_refuse_fractions():
    # a fraction is refused, not truncated or carried into range(); each error names the field
    for key, bad in (("num_envs", 1.5), ("decimation", 4.5), ("solver_iterations", 2.5),
                     ("solver_ls_iterations", True), ("nconmax", 10.5), ("njmax", 20.5),
                     ("max_triangle_pairs_per_env", 64.5), ("max_corridors", 3.5),
                     ("obs.history_length", 2.5)):
        cfg = SimConfig()
        *sec, name = key.split(".")
        setattr(getattr(cfg, sec[0]) if sec else cfg, name, bad)
        prefix = "" if key == "num_envs" else ("" if sec else "sim.")
        with pytest.raises(ValueError, match=re.escape(f"{prefix}{key} must be an integer in [")):
            cfg.validate()
    with pytest.raises(ValueError, match=r"sim.solver_iterations = 0 is outside the allowed range"):
        SimConfig(solver_iterations=0).validate()
    for key, bad in (("num_steps_per_env", 24.5), ("max_iterations", 10.5),
                     ("num_learning_epochs", 5.5), ("num_mini_batches", 4.5),
                     ("save_interval", 2.5), ("actor_hidden_dims", (512, 25.6))):
        with pytest.raises(ValueError, match=rf"train.{key}(\[1\])? must be an integer in \["):
            cp.TrainConfig(**{key: bad}).validate()
    with pytest.raises(ValueError, match=r"train.seed = -1 is outside the allowed range"):
        cp.TrainConfig(seed=-1).validate()
    with pytest.raises(ValueError, match=r"train.critic_hidden_dims needs at least one"):
        cp.TrainConfig(critic_hidden_dims=()).validate()


def test_unchecked_fields_now_checked_and_bools_stay_bools():
    from corridorpush.presets import apply_overrides

    for key, bad in (("fall_height", float("nan")), ("fall_tilt", 0.0), ("max_base_speed", -1.0),
                     ("rigid_gap", 2.0), ("env_spacing", float("inf"))):
        with pytest.raises(ValueError, match=re.escape(f"sim.{key} = ")):
            SimConfig(**{key: bad}).validate()
    cfg = SimConfig()
    cfg.reward.foot_clearance_target = float("nan")
    with pytest.raises(ValueError, match=r"reward.foot_clearance_target = nan is outside"):
        cfg.validate()
    # "--set corridor.curriculum=False" is a bool; "no" is refused, not taken as true
    assert apply_overrides(SimConfig(), ["corridor.curriculum=False"]).corridor.curriculum is False
    assert apply_overrides(SimConfig(), ["obs.noise=true"]).obs.noise is True
    for key, bad in (("corridor.curriculum", "no"), ("terminate_on_base_contact", 1)):
        cfg = apply_overrides(SimConfig(), [f"{key}={bad}"])
        name = key if "." in key else "sim." + key
        with pytest.raises(ValueError, match=re.escape(f"{name} must be true or false, got")):
            cfg.validate()
    with pytest.raises(ValueError, match=r"train.tf32 must be true or false, got 'yes'"):
        cp.TrainConfig(tf32="yes").validate()


def test_config_round_trip_and_presets():
    cfg = cp.preset("noc")
    assert not cfg.obs.corridor_obs
    assert cp.preset("noa").reward.r5_motion1 == 0.0 and cp.preset("noa").reward.r1_nav_obj == 5.0
    assert SimConfig.from_dict(cfg.to_dict()) == cfg
    with pytest.raises(ValueError, match="preset"):
        cp.preset("nope")
    assert math.isclose(SimConfig().policy_dt, 0.02) and SimConfig().max_episode_steps == 1000


def test_episode_arrival_and_success_rates():
    """info["episode"]["arrival"/"success"]: share of finished episodes that end with the box at
    the final goal, and that did so with robot and box inside the corridor at every step."""
    sim = make(quiet_cfg(episode_length_s=0.2))  # 10 policy steps
    sim.reset()
    half = 0.5 * sim.scene.params.box_size[:, 0]
    box = np.stack([0.75 + half, np.zeros(N)], axis=1)
    wide = np.array([[-1.0, -1.5], [4.0, -1.5], [4.0, 1.5], [-1.0, 1.5]])
    ahead = np.array([[0.5, -1.5], [4.0, -1.5], [4.0, 1.5], [0.5, 1.5]])  # robot (x = 0) outside
    corridors = np.stack([wide, ahead, wide, wide])
    goals = box.copy()
    goals[2:] = [[3.5, 0.0], [3.5, 0.5]]  # envs 2, 3: goal far away
    sim.set_task(np.arange(N), corridors, goals, robot_pose=np.zeros((N, 3)), box_pos=box)
    zero = torch.zeros(N, 12)
    for _ in range(10):
        out = sim.step(zero)
    assert out.time_out.all()
    ep = out.info["episode"]
    # arrival: envs 0, 1 of 4; success: env 0 only (env 1's robot stood outside its corridor)
    assert float(ep["arrival"]) == pytest.approx(0.5)
    assert float(ep["success"]) == pytest.approx(0.25)
