"""The sections of the config tree that follow one paper table each (re-exported by
``corridorpush.config``, which holds ``SimConfig``, ``TrainConfig`` and the presets), and the
range checks every ``validate()`` uses.

* :class:`ObservationConfig`  Tables I, II, IX (actor/critic layout, scales, noise, history)
* :class:`RewardConfig`       Tables III-V (locomotion and navigation reward scales)
* :class:`CostConfig`         Tables VI-VII (cost scales, thresholds, targets, fall cost)
* :class:`RandomizationConfig` Table VIII (physical randomisation)
* :class:`CorridorConfig`     Section III-B (corridor construction, curriculum, task sampling)
* :class:`TerrainConfig`      Section IV-A.2 (rough 90 % / slopes 10 %)
"""

from __future__ import annotations

import dataclasses
import math
import numbers
from dataclasses import dataclass, field  # noqa: F401

import numpy as np

from .layout import COST_NAMES, REWARD_NAMES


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
    given = v
    if isinstance(v, bool) or not isinstance(v, numbers.Real):
        raise ValueError(f"{name} must be a number in {'(' if lo_open else '['}{lo}, {hi}], "
                         f"got {v!r}")
    v = float(v)
    if not math.isfinite(v) or v < lo or v > hi or (lo_open and v == lo):
        br = "(" if lo_open else "["
        shown = given if isinstance(given, numbers.Real) and not isinstance(given, bool) else v
        raise ValueError(f"{name} = {shown} is outside the allowed range {br}{lo}, {hi}]")


def check_int(name: str, v, lo: int, hi: int) -> int:
    """``v`` as an int in [lo, hi]; a fraction (4.5), a bool or a string is refused, not cast."""
    if isinstance(v, bool) or not isinstance(v, numbers.Integral):
        raise ValueError(f"{name} must be an integer in [{lo}, {hi}], got {v!r}")
    if not lo <= int(v) <= hi:
        raise ValueError(f"{name} = {v} is outside the allowed range [{lo}, {hi}]")
    return int(v)


def _check_bool_fields(obj, prefix: str) -> None:
    """Every field of dataclass ``obj`` declared ``bool`` holds a bool: a string such as
    ``"False"`` (an override that is not JSON) would otherwise count as true."""
    for f in dataclasses.fields(obj):
        v = getattr(obj, f.name)
        if f.type in ("bool", bool) and not isinstance(v, (bool, np.bool_)):
            raise ValueError(f"{prefix}{f.name} must be true or false, got {v!r}")


def check_seed(seed, owner: str = "") -> int:
    """``seed`` as an int in [0, 2**31) (every Warp and NumPy stream is salted from it), else a
    ValueError naming it (``owner``: a prefix such as ``"TaskLayer: "``)."""
    if isinstance(seed, bool) or not isinstance(seed, numbers.Integral) \
            or not 0 <= int(seed) < 2**31:
        raise ValueError(f"{owner}seed = {seed!r} is outside the allowed range [0, 2**31)")
    return int(seed)


@dataclass
class ObservationConfig:
    """Tables I, II and IX."""

    history_length: int = 10
    """Actor history frames (section III-B). Flattened time-major, **oldest first, newest last**."""
    corridor_obs: bool = True
    """Table I ``*masked``: False zeroes the 8 corridor vertex values (NoC ablation)."""
    corridor_order: str = "push"
    """Which corridor vertex comes first (Table I gives 4 vertices, not their order). "push": the
    CCW order is rotated every step so that edge 0 is the one on the right of the push direction
    (box -> local goal), edge 1 the front: a corridor in any orientation then reads like the
    training corridors, which are built along the push direction (kernels/corridor.py,
    order_corridor_by_push). "given": the order in which the corridor was stored."""
    corridor_inset: float = 0.0
    """Safety margin [m]: the actor sees each corridor shrunk by this much on every side (each
    vertex moved inward along its two edges, by at most half an edge: a corridor narrower than
    twice the inset collapses to its centre line, never turns inside out). Costs, success and
    every reported distance keep the true corridor. The policy keeps inside what it sees about
    as well as it was trained to, so its few centimetres of overshoot then stay inside the true
    corridor (a planner's obstacle inflation, applied at the robot); 0 (default) shows the
    corridor as given."""
    noise: bool = True
    """Add the uniform noise of Table IX to the actor observation."""
    noise_level: float = 1.0
    """Multiplier on every Table IX noise scale."""
    clip: float = 100.0
    """Observations are clipped to +-clip after scaling (legged_gym convention)."""

    def validate(self):
        check_int("obs.history_length", self.history_length, 1, 100)
        if self.corridor_order not in ("push", "given"):
            raise ValueError(f"obs.corridor_order = {self.corridor_order!r} is not allowed; "
                             "allowed: 'push', 'given'")
        _check_value("obs.corridor_inset", self.corridor_inset, 0.0, 0.2)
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
    goal_hold_radius: float = 0.0
    """[m] While the box centre is closer than this to its local goal, r8-r10 (whose direction is
    p_goal - p_obj's) take their aligned value, 1: a box resting on its goal gives no direction to
    walk round to (at a few cm that direction turns with every jiggle of the box). 0: the paper's
    terms everywhere (default)."""

    def scales(self) -> list[float]:
        return [float(getattr(self, n)) for n in REWARD_NAMES]

    def validate(self):
        for n in REWARD_NAMES:
            _check_value(f"reward.{n}", getattr(self, n), 0.0, 1e4)
        _check_value("reward.base_height_target", self.base_height_target, 0.05, 1.0)
        _check_value("reward.min_speed", self.min_speed, 0.0, 10.0, lo_open=True)
        _check_value("reward.foot_clearance_target", self.foot_clearance_target, -1.0, 1.0)
        _check_value("reward.goal_hold_radius", self.goal_hold_radius, 0.0, 0.5)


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
    corridor_buffer: float = 0.0
    """Distance inside the corridor's edges [m] within which the two corridor costs already
    count: robot base or box centre costs 1 once it is closer than this to any edge (the
    evaluation's inside test is never moved). 0 = the paper's cost, on the edge. A policy trained
    with the paper's cost keeps the box or the base a few centimetres outside an edge it pushes
    along (the corner mission, session 4); a buffer asks for room. At most 0.15 m, below the
    smallest training margin (0.2 m), so that a training corridor keeps an inside. 0.05 left a
    corridor least often of three warm-started runs (session 36; docs/task.md); the shipped
    policy's config carries it."""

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
        _check_value("cost.corridor_buffer", self.corridor_buffer, 0.0, 0.15)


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
    box of the robot, box and sub-goal projections on d = unit(p_goal - p_obj) and d_perp (or, for
    ``random_axis_fraction`` of them, on a frame turned by a uniform angle), grown by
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
    goal_angle: float = math.pi
    """Half-angle [rad] of the box->goal direction about the robot->box line. pi (any
    direction) is what Table XI draws; session 1-3 training used pi / 2, and iteration 863
    arrived in 78 % of such tasks but 50 % with any direction (CPU, 32 envs, no pushes)."""
    goal_behind_fraction: float = 0.0
    """Share of training resets whose goal lies behind the box: ``|gamma| ~ U[goal_behind_angle,
    goal_angle]`` instead of ``U[0, goal_angle]``, so that with the defaults the goal is more than
    135 degrees off the robot->box line in ``0.25 + 0.75 f`` of the resets (0.25 at f = 0, as Table
    XI draws it). The shipped policy arrives in 58 % of Table XI's trials there and in 92 %
    within 45 degrees (docs/results.md); f trains more walk rounds. 0 = the uniform draw."""
    goal_behind_angle: float = 0.75 * math.pi
    """Lower edge [rad] of ``|gamma|`` for the ``goal_behind_fraction`` resets (135 degrees, the
    last bin of the evaluation's goal-angle breakdown)."""
    random_axis_fraction: float = 0.5
    """Share of training corridors whose frame is turned by a uniform angle about the box
    instead of following the push direction d (section III-B aligns them with d): the bounding
    box of robot, box and sub-goal in that frame, grown by the margin. Table XI's corridors are
    randomly oriented; on a Table XI cell (Size 0.4, Level 1, 32 trials, CPU) iteration 863,
    trained on aligned corridors only, arrived in 6 % of the trials as drawn and in 56 % with each
    corridor turned onto the box->goal line (with ``obs.corridor_order = "push"``, which reads a
    turned corridor's vertices in the training order: 38 % as drawn). 0 = the paper's training
    corridors."""
    walkround_clearance: float = 0.35
    """Training corridors for a robot that is not yet behind the box also hold the two points of
    the walk round it [m beyond the box's half size]: the pushing stance behind the box and the
    pass beside it on the robot's side (kernels/corridor_tasks.py, walkround_bounds). The
    paper's corridor (the bounding box of robot, box and sub-goal grown by the margin) is a
    strip as narrow as twice the margin (0.4 m at level 2) when the goal lies behind the box:
    no room to walk round a box of up to 0.6 m without leaving it, so every walk round costs
    corridor violations. Table XI (whose corridors have room) fails exactly there: iteration
    2231 (trained on such goals in such strips) arrives in 1 % of the trials with the goal more
    than 135 degrees off the robot->box line, iteration 863 (never trained on them) in 6 %,
    2231 in 85 % within 45 degrees. The default 0.35 is trained with since session 27:
    iteration 4110 arrives in 32 % beyond 135 degrees, session 28's Full (1594 iterations from
    scratch with it) in 59 %, iteration 3800 of that run (shipped in sessions 29-31) in 58 %,
    succeeding in 56 % (1594: 49 %; session 32's weight average: 58 and 57 %; session 34's: 72
    and 70 %; session 35's: 84 and 79 %; session 36's: 89 and 86 %). 0 = the paper's
    corridors."""
    walkround_clearance_min: float | None = None
    """Lower end [m] of a per-corridor draw of the walk-round clearance, U[min,
    walkround_clearance]; None: every corridor uses walkround_clearance. Table XI's corridors
    (a random rectangle about robot and box grown by Size) often leave less room behind the box
    than training corridors with the full clearance do: the stance where the base stands to push
    the box at its local goal lies less than 0.3 m inside C0 in 31 % of the trials (none of the
    training corridors leave less than 0.1 m), and the shipped policy succeeds in 27-40 % of
    those below 0.1 m and in 83 % with 0.3 m or more (docs/results.md, session 33). A lower
    ``min`` trains tight walk rounds; -0.2 gives the room of Table XI's first corridors, and
    trained so (warm-started beside a run without it, session 34) it lowered Table XI success
    from 72.5 to 67.6 % (25 trials gained, 46 lost; with less than 0.1 m of room 19 of 33
    against 14 of 33, too few to tell). A clearance of -0.2 or less adds nothing (the two
    points then lie within the smallest margin, 0.2 m, of the box centre): that corridor is the
    paper's. In [-0.3, walkround_clearance]."""
    goal_tolerance: float = 0.25
    """Box within this planar distance of the local goal counts as reached [m]."""
    resample_on_reach: bool = True
    corner_fraction: float = 0.0
    """Share of training resets that draw a perpendicular-turn task instead (two corridors at a
    right angle, the paper's stated failure case; see kernels/corridor_tasks.py store_corner_task).
    0 = the paper's training distribution."""
    corner_stance: float = 0.6
    """Corner tasks: room the second corridor leaves behind the turn for the robot, beyond the box's
    half size and before the margin [m]. The robot's base stands about 0.7 m behind the turn when
    the switch fires (the box within ``goal_tolerance`` of it, the base about 0.45 m behind a 0.6 m
    box's centre); the ``corner`` mission leaves 0.65 m, and its only time outside is that
    hand-off (docs/results.md, session 29). Smaller values train tight hand-offs."""
    handoff_fraction: float = 0.0
    """Share of training resets that draw a hand-off task (kernels/corridor_tasks.py
    store_handoff_task): two corridors whose second one is built as Table XI's and the
    planner's are, around the local goal, the final goal and a pushing stance ``handoff_stance``
    behind the local goal, not around where the robot stands; the turn between them is drawn
    U[-handoff_turn, handoff_turn]. Training corridors built around the robot (the paper's) never
    leave it outside at a switch; Table XI's can. Trained with 0.2 (session 37, about 980
    iterations warm-started beside a run without it) it changed neither Table XI success nor
    the trials lost at a hand-off (24 against 22 of 216 on Level 2, 0.3 m); those were nearly
    all trials that no policy could win, since handed over with the robot inside
    (docs/evaluation.md, docs/sample_eval/handoff_s37.md). 0 = the paper's training tasks.
    corner_fraction + handoff_fraction <= 1."""
    handoff_turn: float = math.pi / 2
    """Hand-off tasks: largest turn [rad] between the two corridors' directions. pi/2: Table
    XI's chains turn by at most a right angle (its local goal is the point of the first corridor
    nearest the goal, so the box's path to it and the next one's meet at 90 degrees or less)."""
    handoff_approach: float = math.pi
    """Hand-off tasks: largest angle [rad] between the robot->box line and the first push: a
    robot that does not stand behind the box walks round it first, inside the first corridor
    (which holds that walk round, as training corridors do: walkround_clearance). pi: any, as in
    Table XI (its box lies at any bearing from the robot, its local goal anywhere about the box).
    0: the robot starts behind the box and the push is straight; the shipped policy (session 36)
    then keeps inside at 59 of 64 hand-off tasks (bench/task_probe.py, seed 7, CPU)."""
    handoff_stance: float = 0.6
    """Hand-off tasks: how far behind the local goal, along the first push direction, the
    second corridor's pushing stance lies [m] (Table XI's and the planner's 0.6 m)."""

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
        _check_value("corridor.goal_behind_fraction", self.goal_behind_fraction, 0.0, 1.0)
        _check_value("corridor.goal_behind_angle", self.goal_behind_angle, 0.0, math.pi)
        if self.goal_behind_fraction > 0 and self.goal_behind_angle > self.goal_angle:
            raise ValueError(
                f"corridor.goal_behind_angle ({self.goal_behind_angle:.4g} rad) must be <= "
                f"corridor.goal_angle ({self.goal_angle:.4g} rad) when "
                f"corridor.goal_behind_fraction > 0 ({self.goal_behind_fraction:g}): "
                f"behind-the-box goals are drawn in [goal_behind_angle, goal_angle]")
        _check_value("corridor.goal_tolerance", self.goal_tolerance, 0.0, 5.0, lo_open=True)
        _check_value("corridor.curriculum_momentum", self.curriculum_momentum, 0.0, 1.0)
        _check_value("corridor.corner_fraction", self.corner_fraction, 0.0, 1.0)
        _check_value("corridor.corner_stance", self.corner_stance, 0.0, 2.0)
        _check_value("corridor.handoff_fraction", self.handoff_fraction, 0.0, 1.0)
        if self.corner_fraction + self.handoff_fraction > 1.0 + 1e-9:
            raise ValueError(
                f"corridor.corner_fraction + corridor.handoff_fraction = "
                f"{self.corner_fraction:g} + {self.handoff_fraction:g} must be <= 1 (each is a "
                f"share of the training resets)")
        _check_value("corridor.handoff_turn", self.handoff_turn, 0.0, math.pi)
        _check_value("corridor.handoff_approach", self.handoff_approach, 0.0, math.pi)
        _check_value("corridor.handoff_stance", self.handoff_stance, 0.0, 2.0)
        _check_value("corridor.random_axis_fraction", self.random_axis_fraction, 0.0, 1.0)
        _check_value("corridor.walkround_clearance", self.walkround_clearance, 0.0, 2.0)
        if self.walkround_clearance_min is not None:
            _check_value("corridor.walkround_clearance_min", self.walkround_clearance_min,
                         -0.3, float(self.walkround_clearance))

    def walkround_clearance_lo(self) -> float:
        """Lower end of the walk-round clearance draw [m] (walkround_clearance_min, or
        walkround_clearance itself when that is None: no draw)."""
        lo = self.walkround_clearance_min
        return float(self.walkround_clearance if lo is None else lo)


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
