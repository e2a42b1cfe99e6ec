"""One dataclass tree for the whole library, sections following the paper's tables.

The paper's values are the defaults. The table sections live in ``config_sections.py`` and are
re-exported here. Ranges are ``(min, max)`` tuples; a range of zero width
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
import math
from dataclasses import dataclass, field
from typing import Any

from .config_sections import (CorridorConfig, CostConfig,  # noqa: F401
                              ObservationConfig, RandomizationConfig, RewardConfig,
                              TerrainConfig, _check_bool_fields, _check_range, _check_value,
                              check_int, check_seed)
from .layout import (ACTOR_FRAME_DIM, ACTOR_TERMS, COST_NAMES, CRITIC_PRIV_DIM,  # noqa: F401
                     CRITIC_TERMS, REWARD_NAMES)

# robot shapes that meet the ground under ``SimConfig.terrain_colliders`` (None: all of them)
TERRAIN_COLLIDERS = {
    "all": None,
    "low": ("trunk_collision", "head_lower", "calf_upper", "calf_lower", "foot"),
}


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
    random-action policy steps, float rounding; tests/test_sim_terrain.py) and ``euler`` skips the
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
    terrain_contacts: str = "probes"
    """Who writes the robot-terrain and box-terrain contacts on a heightfield: ``probes`` (our
    closed-form kernels, ``kernels/terrain_contacts.py``: points of each shape against the
    triangles near them, appended to Newton's contact buffer; every other pair stays Newton's)
    or ``newton`` (Newton's CollisionPipeline: GJK/MPR on each triangle prism, then contact
    reduction; the default until session 10). Same contact records for feet and box corners,
    same resting heights, and the shipped policy's Table XI within noise (docs/simulation.md);
    on the CPU the step is 1.3-1.4 times faster. Flat ground and the mesh collider always use
    Newton's."""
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
    max_triangle_pairs_per_env: int = 64
    """Capacity of Newton's heightfield/mesh triangle-pair buffer (and of its global contact
    reducer), per env: ``max(max_triangle_pairs_per_env * num_envs, MIN_TRIANGLE_PAIRS)``
    pairs, shared by all worlds. A robot on 0.4 m cells uses about 25 pairs (mean 24.6, at
    most 27 a world over 64 envs under random actions; 35 with wild actions and no fall
    terminations, 4 envs; CPU, mixed terrain), so 64 leaves 2.5 times the mean, and the floor
    of 1 024 covers a few worlds of fallen robots. 0 leaves it to Newton, whose estimate never
    falls below 1 000 000 pairs (3 072 a world at 4096 envs: 12.6 M pairs, 896 MiB of buffers,
    probed every physics step). Both give the same trajectory (tested). An overflow drops
    contacts (Newton prints a warning)."""
    contact_hashtable_factor: float = 1.0
    """Newton's ``contact_reduction_hashtable_size_factor``: reduction-hashtable entries per
    triangle pair of capacity (Newton's default is 0.25, sized for its large estimate; at 64
    pairs a world that hashtable is too small and drops contacts: the robot stands 9 mm
    lower)."""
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
        check_int("num_envs", self.num_envs, 1, 1 << 20)
        _check_value("sim.dt", self.dt, 1e-4, 0.05)
        check_int("sim.decimation", self.decimation, 1, 100)
        _check_value("sim.episode_length_s", self.episode_length_s, 0.1, 3600.0)
        _check_value("sim.action_scale", self.action_scale, 0.0, 10.0, lo_open=True)
        _check_value("sim.hip_scale_reduction", self.hip_scale_reduction, 0.0, 1.0, lo_open=True)
        if len(self.default_joint_pos) != 12:
            raise ValueError("sim.default_joint_pos needs 12 values (FL, FR, RL, RR x hip, thigh, "
                             "calf)")
        _check_value("sim.spawn_height", self.spawn_height, 0.1, 2.0)
        _check_value("sim.fall_height", self.fall_height, 0.0, 1.0)
        _check_value("sim.fall_tilt", self.fall_tilt, 0.0, math.pi, lo_open=True)
        _check_value("sim.max_base_speed", self.max_base_speed, 0.0, 1e4, lo_open=True)
        _check_value("sim.rigid_gap", self.rigid_gap, 0.0, 1.0)
        _check_value("sim.env_spacing", self.env_spacing, 0.0, 1e4)
        if self.solver_integrator not in ("implicitfast", "euler"):
            raise ValueError(f"sim.solver_integrator = {self.solver_integrator!r}; allowed: "
                             "implicitfast, euler")
        if self.solver_cone not in ("pyramidal", "elliptic"):
            raise ValueError(f"sim.solver_cone = {self.solver_cone!r}; allowed: pyramidal, elliptic")
        check_int("sim.solver_iterations", self.solver_iterations, 1, 1000)
        check_int("sim.solver_ls_iterations", self.solver_ls_iterations, 1, 1000)
        _check_value("sim.solver_impratio", self.solver_impratio, 0.0, 1000.0, lo_open=True)
        if self.terrain_colliders not in TERRAIN_COLLIDERS:
            raise ValueError(f"sim.terrain_colliders = {self.terrain_colliders!r}; allowed: "
                             + ", ".join(TERRAIN_COLLIDERS))
        if self.terrain_contacts not in ("newton", "probes"):
            raise ValueError(f"sim.terrain_contacts = {self.terrain_contacts!r}; allowed: "
                             "newton, probes")
        if self.contacts != "newton":
            raise ValueError(f"sim.contacts = {self.contacts!r}; allowed: newton")
        check_int("sim.max_triangle_pairs_per_env", self.max_triangle_pairs_per_env, 0, 100000)
        _check_value("sim.contact_hashtable_factor", self.contact_hashtable_factor, 0.0, 16.0,
                     lo_open=True)
        check_int("sim.nconmax", self.nconmax, 8, 4096)
        check_int("sim.njmax", self.njmax, 16, 16384)
        check_int("sim.max_corridors", self.max_corridors, 1, 64)
        for i, ob in enumerate(self.obstacles):
            if len(ob) != 6:
                raise ValueError(f"sim.obstacles[{i}] needs (cx, cy, size_x, size_y, height, yaw)")
            for j, nm in ((2, "size_x"), (3, "size_y"), (4, "height")):
                _check_value(f"sim.obstacles[{i}].{nm}", ob[j], 0.0, 100.0, lo_open=True)
        _check_bool_fields(self, "sim.")
        for name in ("obs", "reward", "cost", "rand", "corridor", "terrain"):
            _check_bool_fields(getattr(self, name), name + ".")
            getattr(self, name).validate()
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
    entropy_coef_final: float = 0.0
    entropy_anneal_iterations: int = 0
    """With ``entropy_anneal_iterations`` N > 0 the entropy bonus goes linearly from
    ``entropy_coef`` at iteration 0 to ``entropy_coef_final`` at iteration N and stays there
    (the paper's 0.01 explores; 0.003, the shipped config's, arrives more often once the walk
    round is learnt: docs/training.md). N = 0: ``entropy_coef`` throughout, the final value
    unused. Counts iterations, so a warm start from iteration N or later starts at the final
    value."""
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
    np3o_penalty_max: float = 4.6
    np3o_penalty_growth: float = 1.0004
    """Penalty weight kappa_t = min(kappa_max, kappa_0 * growth**t), t = iteration: from 1 it
    reaches the cap of 4.6 at iteration 3 816 (the paper gives no schedule). The cap was 10 until
    session 34: of two runs warm-started side by side from the same policy (about 1 660
    iterations on one H100), the one with kappa held at 4.6 arrived in 82.4 % of 432 Table XI
    trials against 75.5 % (45 gained, 15 lost) and succeeded in 76.6 against 72.5 %, while the
    other's kappa rose from 7.1 to 10 (docs/results.md, session 34). The schedule counts
    iterations, not samples: at 8 192 envs (twice the samples an iteration) kappa reaches the cap
    after twice the samples; a growth of 1.0008 there reaches it after as many samples as 1.0004
    at 4 096 (session 51)."""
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
    graph_update: bool | None = None
    """Replay each minibatch step of the PPO update (gather, losses, backward, clip,
    learning-rate rule, Adam) as one captured CUDA graph instead of hundreds of kernel launches
    from Python (``PPO._static_steps``). ``None`` (default): on where it captures, a CUDA device
    with one rank, else the eager update; ``true``: the static step everywhere (on a CPU it runs
    eagerly, some 15 % slower than the eager update there; with several ranks it stays off, with
    a warning); ``false``: the eager update. On a GPU the eager update is host-bound: 0.182 s
    against 0.055 s graphed at 4 096 envs on an NVIDIA H200, the same steps to the bit (session
    44, which trained Full with it from scratch: 0.277 s an iteration; docs/training.md)."""
    graph_collect: bool | None = None
    """Run the learner's side of each rollout step (sampling, critics, storage writes, CaT,
    statistics, normalisers) from static buffers as two captured CUDA graphs instead of some
    hundred kernel launches from Python (``corridorpush.learn.collect``); the env's step stays
    its own (the Sim's is a Warp graph). ``None`` (default since session 57): on where it
    captures, a CUDA device with one rank, else the eager rollout; ``true``: the static bodies
    everywhere (on a CPU they run eagerly and agree with the eager rollout to the bit; with
    several ranks it stays off, with a warning); ``false``: the eager rollout. Session 57 trained
    Full with it from scratch on an NVIDIA H200 (3 986 iterations, replay-checked to the bit at
    the start): 0.192 s of collection an iteration against 0.224 s for the eager rollout of
    session 56's run (the same machine type, not side by side; docs/training.md)."""

    def validate(self) -> "TrainConfig":
        check_int("train.num_steps_per_env", self.num_steps_per_env, 1, 10000)
        check_int("train.max_iterations", self.max_iterations, 0, 10**9)
        _check_value("train.gamma", self.gamma, 0.0, 1.0)
        _check_value("train.lam", self.lam, 0.0, 1.0)
        _check_value("train.clip_param", self.clip_param, 0.0, 1.0, lo_open=True)
        _check_value("train.learning_rate", self.learning_rate, 0.0, 1.0, lo_open=True)
        check_int("train.entropy_anneal_iterations", self.entropy_anneal_iterations, 0, 10**9)
        check_int("train.num_learning_epochs", self.num_learning_epochs, 1, 1000)
        check_int("train.num_mini_batches", self.num_mini_batches, 1, 100000)
        _check_value("train.desired_kl", self.desired_kl, 0.0, 10.0, lo_open=True)
        _check_value("train.init_noise_std", self.init_noise_std, 0.0, 100.0, lo_open=True)
        if self.schedule not in ("adaptive", "fixed"):
            raise ValueError(f"train.schedule = {self.schedule!r}; allowed: adaptive, fixed")
        if self.constraint_method not in ("np3o", "cat", "both", "none"):
            raise ValueError(f"train.constraint_method = {self.constraint_method!r}; allowed: "
                             "np3o, cat, both, none")
        for nm, dims in (("actor_hidden_dims", self.actor_hidden_dims),
                         ("critic_hidden_dims", self.critic_hidden_dims)):
            if len(dims) < 1:
                raise ValueError(f"train.{nm} needs at least one layer width, got {dims!r}")
            for i, d in enumerate(dims):
                check_int(f"train.{nm}[{i}]", d, 1, 65536)
        for i, p in enumerate(self.cat_p_max):
            _check_value(f"train.cat_p_max[{i}]", p, 0.0, 1.0)
        check_int("train.save_interval", self.save_interval, 1, 10**9)
        check_seed(self.seed, "train.")
        _check_bool_fields(self, "train.")
        for key in ("graph_update", "graph_collect"):
            value = getattr(self, key)
            if value is not None and not isinstance(value, bool):
                raise ValueError(f"train.{key} must be true, false or null (on where it "
                                 f"captures), got {value!r}")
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
                      preset, save_configs, variant_of)
