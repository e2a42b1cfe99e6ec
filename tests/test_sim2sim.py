"""corridorpush/deploy/sim2sim.py: MuJoCo C scene, PD law, measurements, corridor switching,
terminations, an end-to-end run with a random-weight exported policy, and the cross-check of
MuJoCo C against the Newton Sim at nominal parameters."""

import dataclasses
import json
import math

import numpy as np
import pytest
import torch

from corridorpush.config import SimConfig
from corridorpush.deploy import export
from corridorpush.deploy.cli import main as cli_main
from corridorpush.deploy.sim2sim import MujocoScene, inside, roll_pitch, simulate_mission
from corridorpush.evaluation.missions import mission_from_dict
from corridorpush.learn.modules import MLP, EmpiricalNormalization

TOL = 1e-9
"""Absolute tolerance of the hand-worked numbers (float64 throughout)."""
CROSS_SIM_TOL = 2e-3
"""MuJoCo C against the Newton Sim (same solver, float64 vs float32) over 1 s [m, rad]."""

CORRIDOR = [[-0.6, -0.8], [3.2, -0.8], [3.2, 0.8], [-0.6, 0.8]]


def _mission(**kw):
    d = {"name": "straight", "bounds": [-2, 4, -2, 3], "episode_s": 1.0,
         "robot": {"pos": [0, 0], "yaw": 0.0}, "box": {"pos": [0.8, 0], "size": 0.4, "mass": 6},
         "goal": [2.5, 0], "obstacles": [{"center": [1.5, 2.0], "size": [0.5, 0.5], "height": 0.5}],
         "corridors": [{"vertices": CORRIDOR, "local_goal": [2.5, 0]}]}
    d.update(kw)
    return mission_from_dict(d)


@pytest.fixture(scope="module")
def policy_dir(tmp_path_factory):
    torch.manual_seed(0)
    out = tmp_path_factory.mktemp("pol")
    pol = export.inference_module(MLP(690, (512, 256, 128), 12), EmpiricalNormalization(690))
    export.export_policy(pol, SimConfig(), out)
    return out


@pytest.fixture(scope="module")
def contract():
    return export.contract_from_config(SimConfig())


class Zero:
    def __init__(self, contract):
        self.contract = contract

    def __call__(self, obs):
        assert obs.shape == (690,)
        return np.zeros(12, np.float32)


# ------------------------------------------------------------------------------ geometry helpers
def test_inside_hand_worked():
    # square rotated 45 deg with vertices at distance 1 from the origin, CCW
    sq = np.array([[1.0, 0], [0, 1.0], [-1.0, 0], [0, -1.0]])
    assert inside(np.zeros(2), sq)
    assert inside(np.array([0.5, 0.5]), sq)          # on the edge x + y = 1: inside
    assert not inside(np.array([0.6, 0.5]), sq)      # x + y = 1.1 > 1
    assert not inside(np.array([-0.8, -0.3]), sq)    # -x - y = 1.1 > 1


def test_roll_pitch_hand_worked():
    # roll 0.3 about x: q = (cos 0.15, sin 0.15, 0, 0); pitch 0.4 about y
    assert roll_pitch(np.array([math.cos(0.15), math.sin(0.15), 0, 0])) == pytest.approx((0.3, 0))
    assert roll_pitch(np.array([math.cos(0.2), 0, math.sin(0.2), 0])) == pytest.approx((0, 0.4))


# ------------------------------------------------------------------------------ scene
def test_pd_law_hand_worked(contract):
    # one physics step per policy step so the returned torque is the first one, at rest
    c = dataclasses.replace(contract, decimation=1, control_rate_hz=200.0)
    sc = MujocoScene(c, 0.4, 6.0)
    sc.reset(np.zeros(3), np.array([1.5, 0.0]))
    q0 = np.asarray(c.default_joint_pos)
    sc.data.qpos[sc.qadr] = q0 + 0.1
    # a = 0: tau = kp (q0 - (q0 + 0.1)) - kd * 0 = 40 * -0.1 = -4 N m on every joint
    assert np.allclose(sc.apply_action(np.zeros(12)), -4.0, atol=TOL)
    sc.reset(np.zeros(3), np.array([1.5, 0.0]))
    # a = -8 on every joint: target = q0 - 8 * scale: hips -1.0 rad, others -2.0 rad;
    # kp * error = -40 (hip), -80: clipped at 23.7 (hip, thigh), 45.43 (calf)
    assert np.allclose(sc.apply_action(np.full(12, -8.0)), [-23.7, -23.7, -45.43] * 4, atol=TOL)


def test_measurement_conventions(contract):
    sc = MujocoScene(contract, 0.4, 6.0)
    sc.reset(np.array([0.5, -0.2, 0.7]), np.array([1.5, 0.0]))
    raw = sc.measurement(np.array(CORRIDOR, float), np.array([2.5, 0.0]))
    # IMU quaternion (w, x, y, z) of a 0.7 rad yaw; gyro 0 at rest
    assert np.allclose(raw.imu_quat, [math.cos(0.35), 0, 0, math.sin(0.35)], atol=TOL)
    assert np.allclose(raw.imu_gyro, 0.0)
    # SDK order: FR hip first (q0 = -0.1), then FL hip at index 3 (q0 = +0.1)
    assert raw.joint_pos[0] == pytest.approx(-0.1) and raw.joint_pos[3] == pytest.approx(0.1)
    assert np.allclose(raw.robot_pos, [0.5, -0.2]) and np.allclose(raw.box_pos, [1.5, 0.0])
    # box spawn: half size + 5 mm, yawed to face the robot: atan2(-0.2, -1.0)
    bq = sc.data.qpos[sc.box_q:sc.box_q + 7]
    assert bq[2] == pytest.approx(0.205)
    assert 2 * math.atan2(bq[6], bq[3]) == pytest.approx(math.atan2(-0.2, -1.0))


def test_standing_still_with_zero_actions(contract):
    r = simulate_mission(Zero(contract), _mission(), episode_s=1.0)
    assert r.termination == ""
    z = r.result.trajectories.detail["base_pos"][-1, 0, 2]
    assert 0.25 < z < 0.33                 # PD sag below the 0.32 m of the unloaded FK
    assert r.result.trajectories.steps == 50
    assert r.result.outcomes.violation_steps[0] == 0


def test_corridor_switch_and_arrival(contract):
    # box already on the first local goal (0.8, 0) and on the final goal: the first step switches
    # to corridor 1 and counts as an arrival (inside both corridors -> success)
    m = _mission(goal=[0.8, 0.0], corridors=[
        {"vertices": CORRIDOR, "local_goal": [0.8, 0.0]},
        {"vertices": [[-1.0, -1.0], [2.0, -1.0], [2.0, 1.0], [-1.0, 1.0]], "local_goal": [0.8, 0.0]}])
    r = simulate_mission(Zero(contract), m, episode_s=0.1)
    tr, o = r.result.trajectories, r.result.outcomes
    assert tr.seq_index[:, 0].tolist() == [1, 1, 1, 1, 1]
    assert o.arrived[0] and o.success[0] and o.first_arrival_time[0] == pytest.approx(0.02)
    assert r.result.summary["corridors_reached_mean"] == 2.0


def test_robot_outside_corridor_is_a_violation(contract):
    from corridorpush.evaluation.planner import Plan
    # corridor x in [0.5, 3.2]: the box (0.8, 0) is inside, the robot at x = 0 is outside; the
    # mission checker refuses such a corridor, so hand the plan in directly
    corridor = np.array([[[0.5, -0.8], [3.2, -0.8], [3.2, 0.8], [0.5, 0.8]]])
    m = _mission()
    m.plan = lambda: Plan(corridors=corridor, local_goals=np.array([[2.5, 0.0]]),
                          waypoints=np.array([[0.8, 0.0], [2.5, 0.0]]), footprint_radius=0.4)
    r = simulate_mission(Zero(contract), m, episode_s=0.1)          # 5 steps
    tr, o = r.result.trajectories, r.result.outcomes
    assert not tr.robot_inside.any() and tr.box_inside.all() and tr.robot_cost_out.all()
    assert o.violation_steps[0] == 5 and o.violation_time[0] == pytest.approx(0.1)
    assert not o.success[0]


def test_fall_terminates(contract):
    # fall_height 1 m: the standing robot (0.36 m) counts as fallen after the first step
    c = dataclasses.replace(contract, fall_height=1.0)
    r = simulate_mission(Zero(c), _mission(), episode_s=1.0)
    assert r.termination == "fall"
    assert r.result.trajectories.steps == 1 and r.result.outcomes.fell[0]


def test_bad_arguments(contract):
    with pytest.raises(ValueError, match="box_size"):
        MujocoScene(contract, 5.0, 6.0)
    with pytest.raises(ValueError, match="friction"):
        MujocoScene(contract, 0.4, 6.0, friction=0.0)
    with pytest.raises(ValueError, match="flat ground only"):
        simulate_mission(Zero(contract), _mission(terrain="rough"))
    with pytest.raises(ValueError, match="contract"):
        simulate_mission(lambda o: np.zeros(12), _mission())
    with pytest.raises(ValueError, match="episode_s"):
        simulate_mission(Zero(contract), _mission(), episode_s=0.001)
    with pytest.raises(ValueError, match="solver_iterations"):
        MujocoScene(contract, 0.4, 6.0, solver_iterations=(0, 4))


def test_solver_iterations_override(contract):
    sc = MujocoScene(contract, 0.4, 6.0, solver_iterations=(3, 7))
    assert (sc.model.opt.iterations, sc.model.opt.ls_iterations) == (3, 7)
    default = MujocoScene(contract, 0.4, 6.0).model.opt
    assert (default.iterations, default.ls_iterations) == (contract.sim_config["solver_iterations"],
                                                          contract.sim_config["solver_ls_iterations"])


# ------------------------------------------------------------------------------ end to end
def test_exported_policy_end_to_end(policy_dir, tmp_path):
    pol = export.load_exported(policy_dir)
    r = simulate_mission(pol, _mission(), episode_s=0.2)
    tr = r.result.trajectories
    assert tr.steps == 10 or r.termination != ""
    assert tr.base_xy.shape == (tr.steps, 1, 2) and np.all(np.isfinite(tr.base_xy))
    assert r.policy_ms["median"] > 0.0
    assert set(r.to_dict()) >= {"summary", "runs", "termination", "policy_ms", "simulator"}
    # the CLI: report JSON and the Fig.-2 plot
    mfile = tmp_path / "m.json"
    from corridorpush.evaluation.missions import mission_to_dict
    mfile.write_text(json.dumps(mission_to_dict(_mission())))
    assert cli_main(["sim2sim", "--policy", str(policy_dir), "--mission", str(mfile),
                     "--episode-s", "0.1", "--plot", str(tmp_path / "p.png"),
                     "--out", str(tmp_path / "r.json")]) == 0
    rep = json.loads((tmp_path / "r.json").read_text())
    assert rep["summary"]["missions"] == 1 and (tmp_path / "p.png").stat().st_size > 1000
    assert rep["missions"][0]["runs"][0]["runs"][0]["trial_steps"] == 5   # 0.1 s / 0.02 s
    # two noisy repeats differ (noise streams 0 and 1); repeats without noise are refused
    assert cli_main(["sim2sim", "--policy", str(policy_dir), "--mission", str(mfile),
                     "--episode-s", "0.1", "--noise", "--repeats", "2",
                     "--out", str(tmp_path / "r2.json")]) == 0
    rep = json.loads((tmp_path / "r2.json").read_text())
    assert rep["summary"]["n"] == 2 and len(rep["missions"][0]["runs"]) == 2
    # --out naming an existing folder: the report goes into it
    (tmp_path / "reports").mkdir()
    assert cli_main(["sim2sim", "--policy", str(policy_dir), "--mission", str(mfile),
                     "--episode-s", "0.1", "--out", str(tmp_path / "reports")]) == 0
    assert json.loads((tmp_path / "reports" / "sim2sim.json").read_text())["summary"]["n"] == 1
    with pytest.raises(ValueError, match="needs --noise"):
        cli_main(["sim2sim", "--policy", str(policy_dir), "--mission", str(mfile),
                  "--repeats", "2"])


# ------------------------------------------------------------------------------ vs the Newton Sim
@pytest.mark.slow
def test_mujoco_c_matches_newton_sim(contract):
    """Same actions, nominal parameters: MuJoCo C and the Sim's SolverMuJoCo stay together."""
    wp = pytest.importorskip("warp")
    wp.config.quiet = True
    try:
        from corridorpush.sim import Sim
    except ImportError as e:
        pytest.skip(f"Sim not available: {e}")
    from corridorpush.config import RandomizationConfig
    cfg = SimConfig(num_envs=2)
    cfg.terrain = dataclasses.replace(cfg.terrain, kind="flat")
    cfg.rand = RandomizationConfig.off()
    sim = Sim(cfg, device="cpu", seed=0)
    pose = np.array([[0.0, 0.0, 0.4], [0.0, 0.0, 0.4]])
    box = np.array([[1.5, 0.5], [1.5, 0.5]])
    sim.set_task([0, 1], np.repeat(np.array(CORRIDOR, float)[None], 2, 0), np.array([[2.5, 0.0]] * 2),
                 robot_pose=pose, box_pos=box)
    c = export.contract_from_config(cfg)
    sc = MujocoScene(c, float(sim.numpy()["box_size"][0, 0]), float(sim.numpy()["box_mass"][0]))
    sc.reset(pose[0], box[0])
    for t in range(50):
        a = (0.3 * np.sin(0.3 * t + np.arange(12))).astype(np.float32)
        sim.step(torch.from_numpy(np.repeat(a[None], 2, 0)))
        sc.apply_action(a)
    d = sim.numpy()
    assert np.allclose(sc.data.qpos[sc.base_q:sc.base_q + 3], d["base_pos"][0], atol=CROSS_SIM_TOL)
    assert np.allclose(sc.data.qpos[sc.qadr], d["joint_pos"][0], atol=CROSS_SIM_TOL)
