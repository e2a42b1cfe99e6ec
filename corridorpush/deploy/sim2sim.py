"""Sim-to-sim: an exported policy on MuJoCo C (the ``mujoco`` package, CPU) through the deployment
observation builder.

The scene is ``robots/go2.xml`` (no actuators) plus a ground plane, the mission's free box and its
obstacles as static boxes. The control loop is the deployed one: every 20 ms the robot's raw
measurements (IMU quaternion (w, x, y, z) and body-frame gyro, joint encoders in Unitree SDK order,
planar robot and box positions) go through :class:`~.obs_builder.ObservationBuilder`, the policy
gives an action, and the PD law of the Sim (nominal gains, no randomisation)::

    target = q0 + action_scales * a
    tau    = clip(kp (target - q) - kd qdot, -effort, effort)      (qfrc_applied, every physics step)

runs for ``decimation`` MuJoCo steps of ``physics_dt``. Solver options follow the Sim's
``SolverMuJoCo`` (Newton solver, the Sim's integrator, the Sim's cone, impratio and iteration
counts, read from the contract's ``sim_config``). What is the same as in the Sim, step by step:

* spawn: base at ``spawn_height`` above flat ground, yawed, joints at q0, at rest; box at
  ``size / 2 + 0.005``, yawed to face the robot, at rest;
* terminations: fall (base height < fall_height, ``|roll|`` or ``|pitch|`` > fall_tilt), trunk or
  head pressing on the ground with more than 1 N (if ``terminate_on_base_contact``), divergence;
* corridor sequence: after the physics, the box within ``goal_tolerance`` of the active local goal
  switches to the next corridor (not past the last); inside/outside is then read against the
  active corridor, as the Sim's ``robot_inside`` / ``box_inside``;
* scoring: the evaluation harness's :func:`~corridorpush.evaluation.metrics.score` on the
  recorded arrays (success = arrival and inside at every step), so numbers compare one to one.

Not modelled (flat ground only, no pushes, no sensor noise): a mission with rough terrain is
refused.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Callable

import mujoco
import numpy as np

from ..evaluation import metrics
from ..evaluation.missions import Mission, MissionResult
from ..robots import GO2_XML, JOINT_NAMES
from .contract import PolicyContract
from .loader import ExportedPolicy
from .obs_builder import ObservationBuilder, RawMeasurement

BASE_CONTACT_FORCE = 1.0
"""Trunk/head-on-ground force [N] above which the run ends (kernels/terminations.py)."""
BASE_GEOMS = ("trunk_collision", "head_upper", "head_lower")


def _yaw_quat(yaw: float) -> np.ndarray:
    """(w, x, y, z) of a rotation by ``yaw`` about z."""
    return np.array([math.cos(0.5 * yaw), 0.0, 0.0, math.sin(0.5 * yaw)])


def roll_pitch(q: np.ndarray) -> tuple[float, float]:
    """ZYX roll, pitch [rad] of a (w, x, y, z) quaternion (legged_gym's get_euler_xyz)."""
    w, x, y, z = q
    roll = math.atan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))
    pitch = math.asin(max(-1.0, min(1.0, 2.0 * (w * y - z * x))))
    return roll, pitch


class MujocoScene:
    """MuJoCo C model and data of one Go2, one free box, ground and static box obstacles.

    Args:
        contract: the policy contract (physics dt, decimation, q0, gains, effort limits).
        box_size: cube edge [m]; box_mass [kg]; obstacles (K, 6) rows (cx, cy, size_x, size_y,
        height, yaw) [m, rad]; friction: ground, box and obstacle friction (MuJoCo takes the
        larger of two geoms': 0.8 against the feet, as the Sim's nominal 0.8).
    """

    def __init__(self, contract: PolicyContract, box_size: float, box_mass: float,
                 obstacles: np.ndarray | None = None, friction: float = 0.8, xml=GO2_XML,
                 solver_iterations: tuple[int, int] | None = None):
        if not (0.05 <= box_size <= 2.0) or not (0.1 <= box_mass <= 100.0):
            raise ValueError(f"box_size = {box_size} m must lie in [0.05, 2] and box_mass = "
                             f"{box_mass} kg in [0.1, 100]")
        if not (0.0 < friction <= 5.0):
            raise ValueError(f"friction = {friction} is outside the allowed range (0, 5]")
        obstacles = np.zeros((0, 6)) if obstacles is None else np.asarray(obstacles, float)
        if obstacles.ndim != 2 or obstacles.shape[1] != 6:
            raise ValueError(f"obstacles must have shape (K, 6), got {obstacles.shape}")
        self.contract = contract
        sim_cfg = contract.sim_config or {}
        spec = mujoco.MjSpec.from_file(str(xml))
        opt = spec.option
        opt.timestep = contract.physics_dt
        integ = sim_cfg.get("solver_integrator", "euler")
        if integ not in ("euler", "implicitfast"):
            raise ValueError(f"sim_config.solver_integrator = {integ!r}; allowed: euler, "
                             "implicitfast")
        opt.integrator = (mujoco.mjtIntegrator.mjINT_EULER if integ == "euler"
                          else mujoco.mjtIntegrator.mjINT_IMPLICITFAST)
        opt.solver = mujoco.mjtSolver.mjSOL_NEWTON
        cone = sim_cfg.get("solver_cone", "pyramidal")
        if cone not in ("pyramidal", "elliptic"):
            raise ValueError(f"sim_config.solver_cone = {cone!r}; allowed: pyramidal, elliptic")
        opt.cone = (mujoco.mjtCone.mjCONE_PYRAMIDAL if cone == "pyramidal"
                    else mujoco.mjtCone.mjCONE_ELLIPTIC)
        opt.impratio = float(sim_cfg.get("solver_impratio", 1.0))
        its = (int(sim_cfg.get("solver_iterations", 10)),
               int(sim_cfg.get("solver_ls_iterations", 10)))
        if solver_iterations is not None:   # override the contract's caps (e.g. converged 10/10)
            its = tuple(int(v) for v in solver_iterations)
            if len(its) != 2 or not all(1 <= v <= 1000 for v in its):
                raise ValueError(f"solver_iterations = {solver_iterations}: two values "
                                 "(iterations, line-search iterations) in [1, 1000]")
        opt.iterations, opt.ls_iterations = its
        world = spec.worldbody
        world.add_geom(name="ground", type=mujoco.mjtGeom.mjGEOM_PLANE, size=[0, 0, 0.05],
                       friction=[friction, 0.005, 0.0001])
        box = world.add_body(name="box", pos=[0, 0, box_size / 2])
        box.add_freejoint(name="box_free")
        # solid cube about its centre: I = m s^2 / 6 on each axis
        box.mass, box.inertia = box_mass, [box_mass * box_size ** 2 / 6.0] * 3
        box.explicitinertial = True
        box.add_geom(name="box_geom", type=mujoco.mjtGeom.mjGEOM_BOX, size=[box_size / 2] * 3,
                     friction=[friction, 0.005, 0.0001], density=0.0)
        for k, (cx, cy, sx, sy, h, yaw) in enumerate(obstacles):
            world.add_geom(name=f"obstacle_{k}", type=mujoco.mjtGeom.mjGEOM_BOX,
                           pos=[cx, cy, h / 2], quat=_yaw_quat(yaw).tolist(),
                           size=[sx / 2, sy / 2, h / 2], friction=[friction, 0.005, 0.0001])
        self.model = spec.compile()
        self.data = mujoco.MjData(self.model)
        m = self.model
        jid = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, n) for n in JOINT_NAMES]
        if min(jid) < 0:
            raise ValueError(f"{xml} lacks some of the joints {list(JOINT_NAMES)}")
        self.qadr = np.array([m.jnt_qposadr[j] for j in jid])
        self.dadr = np.array([m.jnt_dofadr[j] for j in jid])
        base = m.body("trunk")
        self.base_q = m.jnt_qposadr[base.jntadr[0]]
        self.base_d = m.jnt_dofadr[base.jntadr[0]]
        bj = m.joint("box_free")
        self.box_q, self.box_d = m.jnt_qposadr[bj.id], m.jnt_dofadr[bj.id]
        self.ground = m.geom("ground").id
        self.base_geoms = {m.geom(n).id for n in BASE_GEOMS}
        self.obstacle_geoms = {m.geom(f"obstacle_{k}").id for k in range(len(obstacles))}
        robot_bodies = {b for b in range(m.nbody) if m.body_rootid[b] == base.id}
        self.robot_geoms = {g for g in range(m.ngeom) if m.geom_bodyid[g] in robot_bodies}
        self.box_geom = m.geom("box_geom").id
        self.q0 = np.asarray(contract.default_joint_pos, float)
        self.scales = np.asarray(contract.action_scales, float)
        self.effort = np.asarray(contract.effort_limit, float)
        self.box_size = float(box_size)

    def reset(self, robot_pose: np.ndarray, box_xy: np.ndarray) -> None:
        """Robot at (x, y, spawn_height) with yaw, q = q0, at rest; box facing the robot."""
        d, m = self.data, self.model
        mujoco.mj_resetData(m, d)
        x, y, yaw = (float(v) for v in robot_pose)
        h = float((self.contract.sim_config or {}).get("spawn_height", 0.36))
        d.qpos[self.base_q:self.base_q + 7] = [x, y, h, *_yaw_quat(yaw)]
        d.qpos[self.qadr] = self.q0
        face = math.atan2(y - box_xy[1], x - box_xy[0])
        d.qpos[self.box_q:self.box_q + 7] = [box_xy[0], box_xy[1], self.box_size / 2 + 0.005,
                                             *_yaw_quat(face)]
        mujoco.mj_forward(m, d)

    def apply_action(self, action: np.ndarray) -> np.ndarray:
        """``decimation`` physics steps of the PD law toward q0 + scales * a. Returns the last
        torques (12,) [N m], model order."""
        d, m = self.data, self.model
        target = self.q0 + self.scales * np.asarray(action, float)
        tau = np.zeros(12)
        for _ in range(self.contract.decimation):
            q, qd = d.qpos[self.qadr], d.qvel[self.dadr]
            tau = np.clip(self.contract.kp * (target - q) - self.contract.kd * qd,
                          -self.effort, self.effort)
            d.qfrc_applied[self.dadr] = tau
            mujoco.mj_step(m, d)
        return tau

    def measurement(self, corridor: np.ndarray, goal: np.ndarray) -> RawMeasurement:
        """What the robot would report now: IMU (w, x, y, z) and body-frame gyro (MuJoCo's
        free-joint angular velocity is in the body frame), SDK-ordered joints, UWB positions."""
        d = self.data
        m2s = np.asarray(self.contract.model_to_sdk)
        return RawMeasurement(
            imu_quat=d.qpos[self.base_q + 3:self.base_q + 7].copy(),
            imu_gyro=d.qvel[self.base_d + 3:self.base_d + 6].copy(),
            joint_pos=d.qpos[self.qadr][m2s], joint_vel=d.qvel[self.dadr][m2s],
            robot_pos=d.qpos[self.base_q:self.base_q + 2].copy(),
            box_pos=d.qpos[self.box_q:self.box_q + 2].copy(), corridor=corridor, goal=goal)

    def base_xy(self) -> np.ndarray:
        return self.data.qpos[self.base_q:self.base_q + 2].copy()

    def box_xy(self) -> np.ndarray:
        return self.data.qpos[self.box_q:self.box_q + 2].copy()

    def contacts(self) -> tuple[float, bool]:
        """(trunk/head-on-ground force magnitude [N], robot or box touching an obstacle)."""
        d, m = self.data, self.model
        f_base = np.zeros(3)
        touch = False
        f6 = np.zeros(6)
        for i in range(d.ncon):
            c = d.contact[i]
            g = {int(c.geom1), int(c.geom2)}
            if self.ground in g and g & self.base_geoms:
                mujoco.mj_contactForce(m, d, i, f6)
                f_base += c.frame.reshape(3, 3).T @ f6[:3]   # contact frame -> world
            if g & self.obstacle_geoms and (g & self.robot_geoms or self.box_geom in g):
                touch = True
        return float(np.linalg.norm(f_base)), touch

    def termination(self) -> str:
        """'' while running, else 'diverged', 'fall' or 'base_contact'."""
        d, c = self.data, self.contract
        qb = d.qpos[self.base_q:self.base_q + 7]
        if not (np.all(np.isfinite(d.qpos)) and np.all(np.isfinite(d.qvel))):
            return "diverged"
        cfg = c.sim_config or {}
        if np.linalg.norm(d.qvel[self.base_d:self.base_d + 3]) > cfg.get("max_base_speed", 50.0):
            return "diverged"
        roll, pitch = roll_pitch(qb[3:7] / np.linalg.norm(qb[3:7]))
        if qb[2] < c.fall_height or abs(roll) > c.fall_tilt or abs(pitch) > c.fall_tilt:
            return "fall"
        if cfg.get("terminate_on_base_contact", True) and self.contacts()[0] > BASE_CONTACT_FORCE:
            return "base_contact"
        return ""


def inside(p: np.ndarray, verts: np.ndarray) -> bool:
    """Half-plane test of the Sim: inside iff max_i (p - v_i) . n_i <= 0 with n_i the outward
    normal of CCW edge i, n_i = (e_y, -e_x) / |e| (points on an edge count as inside)."""
    e = np.roll(verts, -1, axis=0) - verts
    n = np.stack([e[:, 1], -e[:, 0]], axis=1) / np.linalg.norm(e, axis=1, keepdims=True)
    return bool(np.max(np.sum((p - verts) * n, axis=1)) <= 0.0)


@dataclass
class Sim2SimResult:
    result: MissionResult
    """The evaluation harness's result type (plots.mission_scene reads it)."""
    termination: str
    """'' (ran to the horizon), 'fall', 'base_contact' or 'diverged'."""
    policy_ms: dict = field(default_factory=dict)
    """Per-step policy latency in this run: median and p99 [ms]."""
    wall_s: float = 0.0

    def to_dict(self) -> dict:
        return {**self.result.to_dict(), "simulator": "mujoco-c " + mujoco.__version__,
                "termination": self.termination, "policy_ms": self.policy_ms,
                "wall_s": self.wall_s}


def simulate_mission(policy: ExportedPolicy | Callable[[np.ndarray], np.ndarray], mission: Mission,
                     contract: PolicyContract | None = None, episode_s: float | None = None,
                     arrival_tolerance: float = 0.25, friction: float = 0.8,
                     noise_seed: int | None = None, noise_level: float = 1.0,
                     progress: Callable[[int, int], None] | None = None,
                     solver_iterations: tuple[int, int] | None = None) -> Sim2SimResult:
    """Run ``mission`` once in MuJoCo C with ``policy`` ((690,) -> (12,), e.g. load_exported's)
    for ``episode_s`` (default the mission's) or until a termination; score it like the Sim.
    ``noise_seed``: add the Sim's Table IX observation noise from this seed (default: none).
    ``solver_iterations``: (iterations, line-search iterations) instead of the contract's."""
    contract = contract if contract is not None else getattr(policy, "contract", None)
    if not isinstance(contract, PolicyContract):
        raise ValueError("simulate_mission needs the policy's contract (pass an ExportedPolicy or "
                         "contract=...)")
    if mission.terrain != "flat":
        raise ValueError(f"mission {mission.name!r} has terrain {mission.terrain!r}; sim2sim "
                         "models flat ground only (allowed: 'flat')")
    horizon = float(mission.episode_s if episode_s is None else episode_s)
    dt = 1.0 / contract.control_rate_hz
    if not (dt <= horizon <= 3600.0):
        raise ValueError(f"episode_s = {horizon} is outside the allowed range [{dt}, 3600] s")
    plan = mission.plan()
    cors, lgs = np.asarray(plan.corridors, float), np.asarray(plan.local_goals, float)
    scene = MujocoScene(contract, mission.box_size, mission.box_mass, mission.obstacles, friction,
                        solver_iterations=solver_iterations)
    rng = None if noise_seed is None else np.random.default_rng(int(noise_seed))
    builder = ObservationBuilder(contract, noise_rng=rng, noise_level=noise_level)
    scene.reset(mission.robot_pose, mission.box_pos)
    builder.reset()
    steps = int(round(horizon / dt))
    rec = {k: [] for k in ("base_xy", "box_xy", "robot_inside", "box_inside", "seq_index", "fall",
                           "done", "obstacle_contact", "robot_cost_out", "box_cost_out")}
    detail = {"base_pos": [], "base_quat": [], "box_pos": [], "box_quat": [], "joint_pos": []}

    def snap():   # Sim conventions: quaternions (x, y, z, w), env-local positions
        d = scene.data
        qb, qx = d.qpos[scene.base_q:scene.base_q + 7], d.qpos[scene.box_q:scene.box_q + 7]
        detail["base_pos"].append(qb[:3].copy())
        detail["base_quat"].append(qb[[4, 5, 6, 3]].copy())
        detail["box_pos"].append(qx[:3].copy())
        detail["box_quat"].append(qx[[4, 5, 6, 3]].copy())
        detail["joint_pos"].append(d.qpos[scene.qadr].copy())

    k, reason, lat = 0, "", []
    base0, box0 = scene.base_xy(), scene.box_xy()
    snap()
    obs = builder.build(scene.measurement(cors[k], lgs[k]))
    t0 = time.perf_counter()
    for t in range(steps):
        ta = time.perf_counter()
        action = np.asarray(policy(obs), dtype=np.float64).reshape(-1)
        lat.append(time.perf_counter() - ta)
        builder.record_action(action)
        scene.apply_action(action)
        reason = scene.termination()
        done = reason != ""
        p_r, p_o = scene.base_xy(), scene.box_xy()
        cost_r, cost_b = not inside(p_r, cors[k]), not inside(p_o, cors[k])   # pre-switch costs
        if not done and np.linalg.norm(p_o - lgs[k]) <= contract.goal_tolerance and k + 1 < len(cors):
            k += 1                                                            # next corridor
        _, touch = scene.contacts()
        for name, v in (("base_xy", p_r), ("box_xy", p_o), ("robot_inside", inside(p_r, cors[k])),
                        ("box_inside", inside(p_o, cors[k])), ("seq_index", k),
                        ("fall", reason == "fall"), ("done", done), ("obstacle_contact", touch),
                        ("robot_cost_out", cost_r), ("box_cost_out", cost_b)):
            rec[name].append(v)
        snap()
        if progress is not None and ((t + 1) % 50 == 0 or t + 1 == steps):
            progress(t + 1, steps)
        if done:
            break
        obs = builder.build(scene.measurement(cors[k], lgs[k]))
    wall = time.perf_counter() - t0
    col = lambda name, dtype: np.asarray(rec[name], dtype=dtype)[:, None]  # noqa: E731  (T, 1, ...)
    traj = metrics.Trajectories(
        dt=dt, base_xy=col("base_xy", np.float32), box_xy=col("box_xy", np.float32),
        robot_inside=col("robot_inside", bool), box_inside=col("box_inside", bool),
        seq_index=col("seq_index", np.int32), fall=col("fall", bool), done=col("done", bool),
        obstacle_contact=col("obstacle_contact", bool),
        robot_cost_out=col("robot_cost_out", bool), box_cost_out=col("box_cost_out", bool),
        base_xy0=base0[None], box_xy0=box0[None], detail_ids=np.zeros(1, dtype=np.int64),
        detail={n: np.asarray(v, np.float32)[:, None] for n, v in detail.items()})
    out = metrics.score(traj, mission.goal[None], arrival_tolerance)
    summary = {**metrics.summarize(out), "corridors": len(cors),
               "corridors_reached_mean": float(np.mean(out.max_seq_index + 1)),
               "obstacle_contact_steps_mean": float(out.obstacle_contact_steps.mean()),
               "episode_s": horizon, "arrival_tolerance": float(arrival_tolerance)}
    ms = 1e3 * np.asarray(lat)
    return Sim2SimResult(
        result=MissionResult(mission=mission, plan=plan, trajectories=traj, outcomes=out,
                             summary=summary),
        termination=reason,
        policy_ms={"median": float(np.median(ms)), "p99": float(np.percentile(ms, 99))},
        wall_s=wall)
