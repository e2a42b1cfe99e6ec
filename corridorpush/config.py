"""One dataclass tree for the whole library, sections following the paper's tables.

The paper's values are the defaults. Ranges are ``(min, max)`` tuples; a range of zero width
(``min == max``) turns that randomisation off. ``validate()`` raises ``ValueError`` naming the field
and the allowed range for anything out of bounds; nothing is clipped silently.

Sections
--------
* :class:`ObservationConfig`  Tables I, II, IX (actor/critic layout, scales, noise, history)
* :class:`RewardConfig`       Tables III-V (locomotion and navigation reward scales)
* :class:`CostConfig`         Tables VI-VII (cost scales, thresholds, targets)
* :class:`RandomizationConfig` Table VIII (physical randomisation)
* :class:`CorridorConfig`     Section III-B (corridor construction, curriculum, task sampling)
* :class:`TerrainConfig`      Section IV-A.2 (rough 90 % / slopes 10 %)
* :class:`SimConfig`          Table X "Simulation" rows, robot model, actuation, solver
* :class:`TrainConfig`        Table X (PPO / NP3O / CaT hyper-parameters)

Named presets (``PRESETS``): ``full``, ``noc`` (corridor observation masked) and ``noa`` (only the
navigation rewards r_1 and r_3), made with :func:`dataclasses.replace`.
"""

from __future__ import annotations

import dataclasses
import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from .layout import (ACTOR_FRAME_DIM, ACTOR_TERMS, COST_NAMES, CRITIC_PRIV_DIM,  # noqa: F401
                     CRITIC_TERMS, REWARD_NAMES)

# robot shapes that meet the ground under ``SimConfig.terrain_colliders`` (None: all of them)
TERRAIN_COLLIDERS = {
    "all": None,
    "low": ("trunk_collision", "head_lower", "calf_upper", "calf_lower", "foot"),
}


def _check_range(name: str, r: tuple[float, float], lo: float = -math.inf, hi: float = math.inf):
    if len(r) != 2:
        raise ValueError(f"{name} must be a (min, max) pair, got {r!r}")
    a, b = float(r[0]), float(r[1])
    if not (math.isfinite(a) and math.isfinite(b)):
        raise ValueError(f"{name} must be finite, got {r!r}")
    if a > b:
        raise ValueError(f"{name}: min {a} > max {b}; a range needs min <= max")
    if a < lo or b > hi:
        raise ValueError(f"{name} = {r!r} is outside the allowed range [{lo}, {hi}]")


def _check_value(name: str, v: float, lo: float = -math.inf, hi: float = math.inf,
                 lo_open: bool = False):
    v = float(v)
    if not math.isfinite(v) or v < lo or v > hi or (lo_open and v == lo):
        br = "(" if lo_open else "["
        raise ValueError(f"{name} = {v} is outside the allowed range {br}{lo}, {hi}]")


@dataclass
class ObservationConfig:
    """Tables I, II and IX."""

    history_length: int = 10
    """Actor history frames (section III-B). Flattened time-major, **oldest first, newest last**."""
    corridor_obs: bool = True
    """Table I ``*masked``: False zeroes the 8 corridor vertex values (NoC ablation)."""
    noise: bool = True
    """Add the uniform noise of Table IX to the actor observation."""
    noise_level: float = 1.0
    """Multiplier on every Table IX noise scale."""
    clip: float = 100.0
    """Observations are clipped to +-clip after scaling (legged_gym convention)."""

    def validate(self):
        _check_value("obs.history_length", self.history_length, 1, 100)
        _check_value("obs.noise_level", self.noise_level, 0.0, 10.0)
        _check_value("obs.clip", self.clip, 0.0, 1e6, lo_open=True)


@dataclass
class RewardConfig:
    """Tables III-V. Each term is computed as the paper writes it (penalties carry their minus sign
    inside the term) and multiplied by its scale and by the policy dt (legged_gym convention)."""

    # Table III (the paper gives no scales; these follow the NP3O Go2 config the paper builds on)
    stumble: float = 0.05
    collision: float = 1.0
    has_contact: float = 0.1
    base_height: float = 10.0
    action_rate: float = 0.01
    action_smoothness: float = 0.01
    upward: float = 0.5
    foot_clearance: float = 0.5
    # Table V
    r1_nav_obj: float = 5.0
    r2_motion_obj: float = 1.0
    r3_nav_robot: float = 2.0
    r4_motion_robot: float = 1.0
    r5_motion1: float = 2.0
    r6_motion2: float = 2.0
    r7_motion3: float = 2.0
    r8_pos1: float = 2.0
    r9_pos2: float = 2.0
    r10_pos3: float = 2.0
    r11_pos4: float = 2.0
    base_height_target: float = 0.30
    """h_target of r_base_height [m], above the terrain under the base."""
    foot_clearance_target: float = -0.22
    """h_target of r_foot_clearance: swing-foot height relative to the base [m] (NP3O)."""
    min_speed: float = 0.05
    """Below this speed [m/s] a velocity direction is undefined and the cosine terms use 0."""
    only_positive: bool = False
    """Clip the total reward at zero (legged_gym option); off by default."""

    def scales(self) -> list[float]:
        return [float(getattr(self, n)) for n in REWARD_NAMES]

    def validate(self):
        for n in REWARD_NAMES:
            _check_value(f"reward.{n}", getattr(self, n), 0.0, 1e4)
        _check_value("reward.base_height_target", self.base_height_target, 0.05, 1.0)
        _check_value("reward.min_speed", self.min_speed, 0.0, 10.0, lo_open=True)


@dataclass
class CostConfig:
    """Tables VI and VII. ``target`` is the fraction of the limit beyond which a joint counts as
    violating (0.9 = soft position limit at 90 % of the range about its middle)."""

    scales: tuple[float, ...] = (1.0, 2.0, 1.0, 0.1, 1.0)
    thresholds: tuple[float, ...] = (0.0, 0.0, 0.0, 0.0, 0.0)
    """Activation threshold d_k of each constraint J_ck <= d_k (Table VII)."""
    pos_limit_target: float = 0.9
    vel_limit_target: float = 1.0
    torque_limit_target: float = 1.0
    fall_cost: float = 100.0
    """Added (times each scale) to the two corridor costs at the step an episode ends in a fall
    or a base contact (not a time-out, not a diverged physics step) [cost-steps]. Without it a
    fall ends the cost stream, so under NP3O falling is the cheapest way out of a corridor that
    the robot or the box is about to leave: in 741 iterations of Full training without it the
    share of episodes that ended in a fall rose from 54 % to 82 % while the steps outside the
    corridor fell from 94 to 14 per episode (NVIDIA H200, session 3). 100 = 1 / (1 - gamma) at
    gamma 0.99: a fall costs what staying outside for good costs. 0 turns it off."""

    def validate(self):
        k = len(COST_NAMES)
        if len(self.scales) != k or len(self.thresholds) != k:
            raise ValueError(f"cost.scales and cost.thresholds need {k} values ({COST_NAMES})")
        for i, n in enumerate(COST_NAMES):
            _check_value(f"cost.scales[{n}]", self.scales[i], 0.0, 1e4)
            _check_value(f"cost.thresholds[{n}]", self.thresholds[i], 0.0, 1e4)
        for n in ("pos_limit_target", "vel_limit_target", "torque_limit_target"):
            _check_value(f"cost.{n}", getattr(self, n), 0.0, 2.0, lo_open=True)
        _check_value("cost.fall_cost", self.fall_cost, 0.0, 1e4)


@dataclass
class RandomizationConfig:
    """Table VIII. Box size/mass/CoM and body mass/CoM are drawn per env when the scene is built
    and again at every reset (written into the model arrays and handed to the solver with
    ``notify_model_changed``); the rest at every reset or step as noted."""

    box_size: tuple[float, float] = (0.2, 0.6)          # edge length [m] (cube)
    box_mass: tuple[float, float] = (2.0, 10.0)         # [kg]
    box_com: tuple[float, float] = (-0.05, 0.05)        # per axis [m]
    body_mass_offset: tuple[float, float] = (-1.0, 3.0)  # added to the trunk [kg]
    motor_strength: tuple[float, float] = (0.9, 1.1)    # torque factor
    friction: tuple[float, float] = (0.2, 1.25)         # ground/box/robot friction coefficient
    gravity_shift: tuple[float, float] = (-1.0, 1.0)    # added to g_z [m/s^2]
    motor_offset: tuple[float, float] = (-0.02, 0.02)   # joint position offset [rad]
    restitution: tuple[float, float] = (0.0, 1.0)       # see docs: no effect under SolverMuJoCo
    body_com: tuple[float, float] = (-0.05, 0.05)       # trunk CoM shift per axis [m]
    kp: tuple[float, float] = (36.0, 44.0)              # PD stiffness [N m/rad]
    kd: tuple[float, float] = (0.9, 1.1)                # PD damping [N m s/rad]
    actuation_lag: tuple[float, float] = (0.0, 0.015)   # [s], rounded to physics steps
    disturbance_force: tuple[float, float] = (0.0, 30.0)  # magnitude on the trunk [N]
    disturbance_interval_s: float = 8.0
    """A new random force is drawn every this many seconds and held until the next draw."""
    push_velocity: tuple[float, float] = (0.0, 3.0)     # planar speed added to the base [m/s]
    push_interval_s: float = 8.0

    def validate(self):
        _check_range("rand.box_size", self.box_size, 0.05, 2.0)
        _check_range("rand.box_mass", self.box_mass, 0.1, 100.0)
        _check_range("rand.box_com", self.box_com, -0.5, 0.5)
        _check_range("rand.body_mass_offset", self.body_mass_offset, -5.0, 20.0)
        _check_range("rand.motor_strength", self.motor_strength, 0.1, 2.0)
        _check_range("rand.friction", self.friction, 0.0, 5.0)
        _check_range("rand.gravity_shift", self.gravity_shift, -5.0, 5.0)
        _check_range("rand.motor_offset", self.motor_offset, -0.5, 0.5)
        _check_range("rand.restitution", self.restitution, 0.0, 1.0)
        _check_range("rand.body_com", self.body_com, -0.2, 0.2)
        _check_range("rand.kp", self.kp, 0.0, 500.0)
        _check_range("rand.kd", self.kd, 0.0, 50.0)
        _check_range("rand.actuation_lag", self.actuation_lag, 0.0, 0.1)
        _check_range("rand.disturbance_force", self.disturbance_force, 0.0, 500.0)
        _check_range("rand.push_velocity", self.push_velocity, 0.0, 10.0)
        _check_value("rand.disturbance_interval_s", self.disturbance_interval_s, 0.0, 1e4, True)
        _check_value("rand.push_interval_s", self.push_interval_s, 0.0, 1e4, lo_open=True)

    @staticmethod
    def off() -> "RandomizationConfig":
        """Every range collapsed to its nominal value (no randomisation)."""
        return RandomizationConfig(
            box_size=(0.4, 0.4), box_mass=(6.0, 6.0), box_com=(0.0, 0.0),
            body_mass_offset=(0.0, 0.0), motor_strength=(1.0, 1.0), friction=(0.8, 0.8),
            gravity_shift=(0.0, 0.0), motor_offset=(0.0, 0.0), restitution=(0.0, 0.0),
            body_com=(0.0, 0.0), kp=(40.0, 40.0), kd=(1.0, 1.0), actuation_lag=(0.0, 0.0),
            disturbance_force=(0.0, 0.0), push_velocity=(0.0, 0.0))


@dataclass
class CorridorConfig:
    """Section III-B: corridor construction, curriculum and training-task sampling.

    Training task (our reading; the paper is terse): the robot spawns at its env origin with a
    random yaw; the box at ``box_distance`` from the robot in a direction within
    ``box_bearing`` of the robot's heading; the final goal at ``goal_distance`` from the box in a
    direction within ``goal_angle`` of the robot->box line. At every command resampling (reset, and
    whenever the box reaches the current local goal within ``goal_tolerance``) a sub-goal
    p_s = p_obj + alpha (p_goal - p_obj), alpha ~ U[0.5 - zeta, 1] is drawn and the corridor is the
    box of the robot, box and sub-goal projections on d = unit(p_goal - p_obj) and d_perp, grown by
    m ~ U[margin]. Observations and navigation rewards see the **sub-goal** (the local goal) while
    its corridor lasts, exactly as a planner's corridor sequence is fed at evaluation.
    """

    zeta_levels: tuple[float, ...] = (0.4, 0.25, 0.0)
    """Curriculum level i uses zeta_levels[i]; level 0 is the start."""
    level_thresholds: tuple[float, ...] = (0.20, 0.30)
    """Achieved share of r_1 (episode mean of exp(-|p_goal - p_obj|)) needed for level 1 and 2."""
    margin_levels: tuple[tuple[float, float], ...] = ((0.4, 0.6), (0.3, 0.6), (0.2, 0.6))
    """Margin range per curriculum level (Table VIII corridor size 0.2-0.6 m, widening)."""
    curriculum: bool = True
    """Per batch: the level moves with the batch mean r_1 share (see curriculum.py)."""
    curriculum_momentum: float = 0.9
    box_distance: tuple[float, float] = (0.6, 1.6)     # [m] robot->box at spawn
    box_bearing: float = math.pi                        # half-angle [rad] about the robot heading
    goal_distance: tuple[float, float] = (1.0, 4.0)    # [m] box->goal (section IV-A.2)
    goal_angle: float = math.pi / 2                     # half-angle [rad] about robot->box line
    goal_tolerance: float = 0.25
    """Box within this planar distance of the local goal counts as reached [m]."""
    resample_on_reach: bool = True
    corner_fraction: float = 0.0
    """Share of training resets that draw a perpendicular-turn task instead (two corridors at a
    right angle, the paper's stated failure case; see kernels/corridor.py store_corner_task).
    0 = the paper's training distribution."""

    def validate(self):
        if len(self.zeta_levels) != len(self.margin_levels) or \
                len(self.level_thresholds) != len(self.zeta_levels) - 1:
            raise ValueError("corridor.zeta_levels, margin_levels need one entry per level and "
                             "level_thresholds one fewer")
        for i, z in enumerate(self.zeta_levels):
            _check_value(f"corridor.zeta_levels[{i}]", z, 0.0, 0.5)
        for i, m in enumerate(self.margin_levels):
            _check_range(f"corridor.margin_levels[{i}]", m, 0.0, 5.0)
        for i, t in enumerate(self.level_thresholds):
            _check_value(f"corridor.level_thresholds[{i}]", t, 0.0, 1.0)
        _check_range("corridor.box_distance", self.box_distance, 0.3, 20.0)
        _check_range("corridor.goal_distance", self.goal_distance, 0.0, 50.0)
        _check_value("corridor.box_bearing", self.box_bearing, 0.0, math.pi)
        _check_value("corridor.goal_angle", self.goal_angle, 0.0, math.pi)
        _check_value("corridor.goal_tolerance", self.goal_tolerance, 0.0, 5.0, lo_open=True)
        _check_value("corridor.curriculum_momentum", self.curriculum_momentum, 0.0, 1.0)
        _check_value("corridor.corner_fraction", self.corner_fraction, 0.0, 1.0)


@dataclass
class TerrainConfig:
    """Section IV-A.2: a mixture of random rough ground (90 %) and slopes (10 %), one patch per env
    (a per-world heightfield), or flat ground (a plane per world)."""

    kind: str = "mixed"
    """``flat`` | ``rough`` | ``slope`` | ``mixed``."""
    slope_fraction: float = 0.1
    difficulty: float = 0.5
    """0..1: rough amplitude = difficulty * max_roughness, slope = difficulty * max_slope."""
    max_roughness: float = 0.05
    """Peak-to-peak height of the rough noise at difficulty 1 [m]."""
    max_slope: float = 0.25
    """Slope (rise over run) at difficulty 1 (0.25 = 14 degrees)."""
    patch_size: float = 12.0
    """Edge length of each env's terrain patch [m] (must hold the whole task)."""
    resolution: float = 0.4
    """Heightfield cell size [m]. 0.4 m: at 0.2 m the whole step was 2.4x slower (133,756 vs
    316,324 env-steps/s, 4096 envs, H100; docs/simulation.md), for bumps of at most
    ``max_roughness`` either way."""
    collider: str = "heightfield"
    """How Newton collides with the terrain: ``heightfield`` (a Newton heightfield per variant)
    or ``mesh`` (the same grid as a triangle mesh, two triangles a cell). Newton meets a sphere
    with a mesh triangle in closed form, with a heightfield triangle through GJK/MPR on its
    extruded prism: at 4096 envs on an H200 the heightfield contacts took 6.6 of the 11.5 ms of
    physics in a policy step (docs/simulation.md), most of it for the foot spheres. A speed
    variant of the bench."""

    def validate(self):
        if self.collider not in ("heightfield", "mesh"):
            raise ValueError(f"terrain.collider = {self.collider!r}; allowed: heightfield, mesh")
        if self.kind not in ("flat", "rough", "slope", "mixed"):
            raise ValueError(f"terrain.kind = {self.kind!r}; allowed: flat, rough, slope, mixed")
        _check_value("terrain.slope_fraction", self.slope_fraction, 0.0, 1.0)
        _check_value("terrain.difficulty", self.difficulty, 0.0, 1.0)
        _check_value("terrain.max_roughness", self.max_roughness, 0.0, 0.5)
        _check_value("terrain.max_slope", self.max_slope, 0.0, 1.0)
        _check_value("terrain.patch_size", self.patch_size, 2.0, 100.0)
        _check_value("terrain.resolution", self.resolution, 0.01, 2.0)


@dataclass
class SimConfig:
    """Table X "Simulation" rows plus the robot, actuation and solver settings."""

    num_envs: int = 4096
    dt: float = 0.005
    decimation: int = 4
    episode_length_s: float = 20.0
    action_scale: float = 0.25
    hip_scale_reduction: float = 0.5
    """Hip actions are scaled by action_scale * hip_scale_reduction (NP3O Go2 config)."""
    default_joint_pos: tuple[float, ...] = (
        0.1, 0.8, -1.5,   # FL hip, thigh, calf (model tree order FL, FR, RL, RR)
        -0.1, 0.8, -1.5,  # FR
        0.1, 1.0, -1.5,   # RL
        -0.1, 1.0, -1.5,  # RR
    )
    spawn_height: float = 0.36
    """Base height above the terrain at reset [m]."""
    fall_height: float = 0.15
    """Terminate when the base is this close to the terrain under it [m]."""
    fall_tilt: float = 1.0
    """Terminate when roll or pitch exceeds this [rad]."""
    terminate_on_base_contact: bool = True
    max_base_speed: float = 50.0
    """Physics is taken as diverged (env reset, counted) above this base speed [m/s]."""
    solver_iterations: int = 10
    """Upper bound on MuJoCo's Newton-solver iterations per physics step (it stops earlier at its
    tolerance). Capping it at 2 (line search 4) cut the solver from 4.5 to 3.3 ms a policy step
    (4096 envs, H100) but leaves the solve unconverged: MuJoCo C and the Sim then part by 9.5 cm
    of base position within 1 s of the same actions, against 2e-7 m at 4 or more (CPU,
    docs/simulation.md). So 10 stays the default."""
    solver_ls_iterations: int = 10
    quiet_solver: bool = True
    """Turn off MuJoCo Warp's per-world "iterations limit reached" prints (a compile-time switch
    of its kernels: changing it recompiles the solver). With thousands of worlds they flood the
    log with thousands of lines a second and slow the step (on the CPU, 500 steps of 8 envs:
    1.53 s quiet vs 2.12 s printing); the step is valid either way."""
    solver_integrator: str = "euler"
    """MuJoCo integrator, ``euler`` or ``implicitfast`` (Newton's default). Our PD law is explicit
    torques, so the only velocity-dependent force is the joint damping of robots/go2.xml, which
    MuJoCo's Euler integrates implicitly as well: both integrate alike (1e-6 m apart after 60
    random-action policy steps, float rounding; tests/test_sim.py) and ``euler`` skips the
    velocity derivatives and their factorisation (CPU, 8 envs: 1.23 vs 1.85 s for 150 policy
    steps; H200, 4096 envs: 327,802 vs 323,191 env-steps/s)."""
    solver_cone: str = "pyramidal"
    """MuJoCo friction cone, ``pyramidal`` or ``elliptic``."""
    solver_impratio: float = 1.0
    """MuJoCo impratio (frictional-to-normal impedance ratio); menagerie's Go2 uses 100."""
    contacts: str = "newton"
    """``newton``: Newton's CollisionPipeline. MuJoCo's own contacts throw boxes off heightfields
    (mujoco_warp) and give no per-shape contact forces to our sensors, so they are not offered."""
    rigid_gap: float = 0.01
    terrain_colliders: str = "all"
    """Which robot shapes collide with the ground: ``all`` (every collision shape of
    robots/go2.xml) or ``low`` (feet, calves, trunk and the lower head sphere: the shapes that
    touch the ground when the robot stands, stumbles or falls; hips, thighs and the upper head
    cylinder then pass through it). Against the box and obstacles every shape collides either way.
    ``low`` is a speed variant of the bench (fewer heightfield pairs per world)."""
    reduce_contacts: bool = True
    """Newton's contact reduction for mesh and heightfield triangles (a hashtable that keeps a
    few contacts per shape pair); ``False`` hands every triangle contact to the solver (more
    rows, no reduction kernels). A speed variant of the bench."""
    nconmax: int = 64
    njmax: int = 160
    env_spacing: float = 0.0
    """0 puts every world at the origin (worlds do not collide with each other)."""
    obstacles: tuple[tuple[float, ...], ...] = ()
    """Static box obstacles placed in every world (missions): each
    ``(cx, cy, size_x, size_y, height, yaw)`` in env-local coordinates [m, rad]. They are
    colliders in the Newton scene, so a collision is physical."""
    max_corridors: int = 8
    """Longest corridor sequence one env can hold (``Sim.set_task``)."""
    obs: ObservationConfig = field(default_factory=ObservationConfig)
    reward: RewardConfig = field(default_factory=RewardConfig)
    cost: CostConfig = field(default_factory=CostConfig)
    rand: RandomizationConfig = field(default_factory=RandomizationConfig)
    corridor: CorridorConfig = field(default_factory=CorridorConfig)
    terrain: TerrainConfig = field(default_factory=TerrainConfig)

    @property
    def policy_dt(self) -> float:
        return self.dt * self.decimation

    @property
    def max_episode_steps(self) -> int:
        return int(round(self.episode_length_s / self.policy_dt))

    def validate(self) -> "SimConfig":
        _check_value("num_envs", self.num_envs, 1, 1 << 20)
        if int(self.num_envs) != self.num_envs:
            raise ValueError(f"num_envs must be an integer, got {self.num_envs}")
        _check_value("sim.dt", self.dt, 1e-4, 0.05)
        _check_value("sim.decimation", self.decimation, 1, 100)
        _check_value("sim.episode_length_s", self.episode_length_s, 0.1, 3600.0)
        _check_value("sim.action_scale", self.action_scale, 0.0, 10.0, lo_open=True)
        _check_value("sim.hip_scale_reduction", self.hip_scale_reduction, 0.0, 1.0, lo_open=True)
        if len(self.default_joint_pos) != 12:
            raise ValueError("sim.default_joint_pos needs 12 values (FL, FR, RL, RR x hip, thigh, "
                             "calf)")
        _check_value("sim.spawn_height", self.spawn_height, 0.1, 2.0)
        if self.solver_integrator not in ("implicitfast", "euler"):
            raise ValueError(f"sim.solver_integrator = {self.solver_integrator!r}; allowed: "
                             "implicitfast, euler")
        if self.solver_cone not in ("pyramidal", "elliptic"):
            raise ValueError(f"sim.solver_cone = {self.solver_cone!r}; allowed: pyramidal, elliptic")
        _check_value("sim.solver_impratio", self.solver_impratio, 0.0, 1000.0, lo_open=True)
        if self.terrain_colliders not in TERRAIN_COLLIDERS:
            raise ValueError(f"sim.terrain_colliders = {self.terrain_colliders!r}; allowed: "
                             + ", ".join(TERRAIN_COLLIDERS))
        if self.contacts != "newton":
            raise ValueError(f"sim.contacts = {self.contacts!r}; allowed: newton")
        _check_value("sim.nconmax", self.nconmax, 8, 4096)
        _check_value("sim.njmax", self.njmax, 16, 16384)
        _check_value("sim.max_corridors", self.max_corridors, 1, 64)
        for i, ob in enumerate(self.obstacles):
            if len(ob) != 6:
                raise ValueError(f"sim.obstacles[{i}] needs (cx, cy, size_x, size_y, height, yaw)")
            for j, nm in ((2, "size_x"), (3, "size_y"), (4, "height")):
                _check_value(f"sim.obstacles[{i}].{nm}", ob[j], 0.0, 100.0, lo_open=True)
        for sec in (self.obs, self.reward, self.cost, self.rand, self.corridor, self.terrain):
            sec.validate()
        return self

    # -------------------------------------------------------------------- save / load
    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> "SimConfig":
        return _from_dict(cls, d)


@dataclass
class TrainConfig:
    """Table X (PPO / NP3O) plus the constrained-learning switches."""

    num_steps_per_env: int = 24
    max_iterations: int = 1500
    gamma: float = 0.99
    lam: float = 0.95
    clip_param: float = 0.2
    entropy_coef: float = 0.01
    value_loss_coef: float = 1.0
    cost_value_loss_coef: float = 1.0
    cost_violation_loss_coef: float = 1.0
    num_learning_epochs: int = 5
    num_mini_batches: int = 4
    max_grad_norm: float = 1.0
    learning_rate: float = 1e-3
    weight_decay: float = 0.0
    schedule: str = "adaptive"
    """``adaptive`` (KL-driven, rsl_rl rule) or ``fixed``."""
    desired_kl: float = 0.01
    init_noise_std: float = 1.0
    actor_hidden_dims: tuple[int, ...] = (512, 256, 128)
    critic_hidden_dims: tuple[int, ...] = (512, 256, 128)
    empirical_normalization: bool = True
    constraint_method: str = "np3o"
    """``np3o`` | ``cat`` | ``both`` | ``none``."""
    np3o_penalty_init: float = 1.0
    np3o_penalty_max: float = 10.0
    np3o_penalty_growth: float = 1.0004
    """Penalty weight kappa_t = min(kappa_max, kappa_0 * growth**t), t = iteration."""
    cat_p_max: tuple[float, ...] = (0.25, 0.25, 0.1, 0.1, 0.1)
    """Constraints-as-Terminations: max termination probability per constraint."""
    cat_tau: float = 0.95
    """Decay of the running maximum of each constraint's violation."""
    save_interval: int = 50
    seed: int = 0
    tf32: bool = True
    """On CUDA, let the learner's matmuls use TF32 tensor cores (torch's
    ``allow_tf32``; set for the process by the runner). The PPO update is 20 mini-batch steps of
    three 512-256-128 MLPs over 24 576 samples, about 3 TFLOP an iteration: some 50 ms at an
    H100's plain-FP32 rate. The Sim does not use torch matmuls."""

    def validate(self) -> "TrainConfig":
        _check_value("train.num_steps_per_env", self.num_steps_per_env, 1, 10000)
        _check_value("train.gamma", self.gamma, 0.0, 1.0)
        _check_value("train.lam", self.lam, 0.0, 1.0)
        _check_value("train.clip_param", self.clip_param, 0.0, 1.0, lo_open=True)
        _check_value("train.learning_rate", self.learning_rate, 0.0, 1.0, lo_open=True)
        _check_value("train.num_learning_epochs", self.num_learning_epochs, 1, 1000)
        _check_value("train.num_mini_batches", self.num_mini_batches, 1, 100000)
        _check_value("train.desired_kl", self.desired_kl, 0.0, 10.0, lo_open=True)
        _check_value("train.init_noise_std", self.init_noise_std, 0.0, 100.0, lo_open=True)
        if self.schedule not in ("adaptive", "fixed"):
            raise ValueError(f"train.schedule = {self.schedule!r}; allowed: adaptive, fixed")
        if self.constraint_method not in ("np3o", "cat", "both", "none"):
            raise ValueError(f"train.constraint_method = {self.constraint_method!r}; allowed: "
                             "np3o, cat, both, none")
        for i, p in enumerate(self.cat_p_max):
            _check_value(f"train.cat_p_max[{i}]", p, 0.0, 1.0)
        return self

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> "TrainConfig":
        return _from_dict(cls, d)


def _from_dict(cls, d: dict[str, Any]):
    """Rebuild a dataclass from ``asdict`` output; unknown keys raise, lists become tuples."""
    kwargs = {}
    fields = {f.name: f for f in dataclasses.fields(cls)}
    for k, v in d.items():
        if k not in fields:
            raise ValueError(f"unknown config field {cls.__name__}.{k}")
        ft = fields[k].type
        sub = _DATACLASSES.get(ft if isinstance(ft, str) else getattr(ft, "__name__", ""))
        if sub is not None and isinstance(v, dict):
            v = _from_dict(sub, v)
        elif isinstance(v, list):
            v = tuple(tuple(x) if isinstance(x, list) else x for x in v)
        kwargs[k] = v
    return cls(**kwargs)


_DATACLASSES = {c.__name__: c for c in (ObservationConfig, RewardConfig, CostConfig,
                                         RandomizationConfig, CorridorConfig, TerrainConfig)}


# presets, config files and overrides live in presets.py (re-exported here)
from .presets import (PRESETS, apply_overrides, full, load_configs, noa, noc,  # noqa: E402,F401
                      preset, save_configs)
