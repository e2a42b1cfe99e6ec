"""Training-task sampling on device: spawn pose, box spawn, final goal, sub-goal alpha, margin.

Reading of ``CorridorConfig`` (section III-B, section IV-A.2; see docs/task.md):

* robot: at the env origin ``(0, 0)`` with yaw ``psi ~ U[-pi, pi)`` [rad];
* box: at distance ``rho_b ~ U[box_distance]`` [m] from the robot, bearing
  ``psi + beta``, ``beta ~ U[-box_bearing, box_bearing]`` [rad] (world frame);
* final goal: at distance ``rho_g ~ U[goal_distance]`` [m] from the box, bearing
  ``atan2(p_box - p_r) + gamma``, ``gamma ~ U[-goal_angle, goal_angle]`` [rad]; for a share
  ``goal_behind_fraction`` of the resets (a last draw picks them) ``|gamma| ~ U[goal_behind_angle,
  goal_angle]`` instead, the sign as drawn: the goal behind the box, where a walk round comes first;
* sub-goal fraction ``alpha ~ U[0.5 - zeta, 1]`` (zeta from the curriculum scalar
  ``TaskArrays.zeta``), corridor margin ``m ~ U[margin_range[0], margin_range[1]]`` [m].

Randomness is counter based: ``wp.rand_init(seed + salt, env * 1_000_003 + counter)`` with
``counter = rng_counter[0]`` (advanced once per policy step by the Sim) and one salt per use below,
so a run is reproducible and the launch can sit inside a captured CUDA graph.
"""

from __future__ import annotations

import warp as wp

from corridorpush.config import CorridorConfig

# Salts, one per random use of the task layer (added to the layer's seed). Spaced 2^20 apart so
# that two seeds only collide when they differ by a multiple of 2^20.
SALT_SPAWN = 11 << 20
"""sample_spawn: robot yaw, box distance and bearing, goal distance and angle."""
SALT_RESET_CORRIDOR = 12 << 20
"""corridor_tasks.reset_corridor: alpha and margin of the first corridor of an episode."""
SALT_RESAMPLE_CORRIDOR = 13 << 20
"""corridor_tasks.resample_corridor: alpha and margin at a command resampling."""

RNG_STRIDE = wp.constant(1000003)
"""Per-env offset stride of the counter-based generator (a prime above 10^6)."""


def salted_seed(seed: int, salt: int) -> int:
    """``seed + salt`` wrapped into the int32 range a kernel parameter holds."""
    return (int(seed) + int(salt) + (1 << 31)) % (1 << 32) - (1 << 31)


@wp.func
def rng_state(seed: int, env: int, counter: int) -> wp.uint32:
    """Generator state of one env at one policy step: rand_init(seed, env * 1_000_003 + counter)."""
    return wp.rand_init(seed, env * RNG_STRIDE + counter)


# Warp passes a generator state to a wp.func by value, so the draws ``u = wp.randf(state)`` are
# taken in the kernels and the funcs below map a uniform u in [0, 1) to each quantity.
@wp.func
def uniform_in(u: float, lo: float, hi: float) -> float:
    """lo + u (hi - lo): U[lo, hi) for u ~ U[0, 1)."""
    return lo + (hi - lo) * u


@wp.func
def alpha_from_uniform(u: float, zeta: float) -> float:
    """Sub-goal fraction alpha = (0.5 - zeta) + u (0.5 + zeta), dimensionless:
    alpha ~ U[0.5 - zeta, 1] for u ~ U[0, 1) (section III-B)."""
    return (0.5 - zeta) + u * (0.5 + zeta)


@wp.func
def margin_from_uniform(u: float, lo: float, hi: float) -> float:
    """Corridor margin m = lo + u (hi - lo) [m]: m ~ U[m_min, m_max] for u ~ U[0, 1)."""
    return uniform_in(u, lo, hi)


@wp.func
def polar_offset(origin: wp.vec2, bearing: float, distance: float) -> wp.vec2:
    """origin + distance (cos bearing, sin bearing) [m]; bearing in the world frame [rad]."""
    return origin + distance * wp.vec2(wp.cos(bearing), wp.sin(bearing))


@wp.kernel
def sample_spawn(
    # Model:
    seed: int,
    box_distance_lo: float,
    box_distance_hi: float,
    box_bearing: float,
    goal_distance_lo: float,
    goal_distance_hi: float,
    goal_angle: float,
    goal_behind_fraction: float,
    goal_behind_angle: float,
    # Data in:
    rng_counter: wp.array(dtype=int),
    env_mask: wp.array(dtype=int),
    external: wp.array(dtype=int),
    # Data out:
    spawn_robot_out: wp.array(dtype=wp.vec3),
    spawn_box_out: wp.array(dtype=wp.vec2),
    final_goal_out: wp.array(dtype=wp.vec2),
):
    """Training spawn for envs with env_mask = 1 and external = 0 (others untouched).

    spawn_robot_out (N,) (x, y, yaw) [m, m, rad]; spawn_box_out, final_goal_out (N,) env-local [m].
    """
    env = wp.tid()
    if env_mask[env] == 0 or external[env] != 0:
        return
    state = rng_state(seed, env, rng_counter[0])
    yaw = uniform_in(wp.randf(state), -wp.pi, wp.pi)
    p_r = wp.vec2(0.0, 0.0)
    # box: p_b = p_r + rho_b (cos(psi + beta), sin(psi + beta))
    rho_b = uniform_in(wp.randf(state), box_distance_lo, box_distance_hi)
    beta = uniform_in(wp.randf(state), -box_bearing, box_bearing)
    p_b = polar_offset(p_r, yaw + beta, rho_b)
    # goal: p_g = p_b + rho_g (cos(theta + gamma), sin(theta + gamma)), theta = bearing(p_b - p_r)
    rho_g = uniform_in(wp.randf(state), goal_distance_lo, goal_distance_hi)
    u_gamma = wp.randf(state)
    gamma = uniform_in(u_gamma, -goal_angle, goal_angle)
    # drawn last, so that goal_behind_fraction = 0 leaves every earlier draw as it was
    if wp.randf(state) < goal_behind_fraction:
        s = 2.0 * u_gamma - 1.0   # U[-1, 1): its sign and |s| ~ U[0, 1] are independent
        gamma = wp.sign(s) * uniform_in(wp.abs(s), goal_behind_angle, goal_angle)
    rb = p_b - p_r
    theta = wp.atan2(rb[1], rb[0])
    p_g = polar_offset(p_b, theta + gamma, rho_g)
    spawn_robot_out[env] = wp.vec3(p_r[0], p_r[1], yaw)
    spawn_box_out[env] = p_b
    final_goal_out[env] = p_g


def launch_sample_spawn(cfg: CorridorConfig, seed: int, rng_counter: wp.array, env_mask: wp.array,
                        task) -> None:
    """Write ``task.spawn_robot``, ``task.spawn_box`` and ``task.final_goal`` for the training envs
    selected by ``env_mask`` ((N,) int32, 1 = reset); external envs keep their spawn and goal."""
    n = task.spawn_robot.shape[0]
    wp.launch(
        sample_spawn, dim=n,
        inputs=[salted_seed(seed, SALT_SPAWN), float(cfg.box_distance[0]),
                float(cfg.box_distance[1]), float(cfg.box_bearing), float(cfg.goal_distance[0]),
                float(cfg.goal_distance[1]), float(cfg.goal_angle),
                float(cfg.goal_behind_fraction), float(cfg.goal_behind_angle), rng_counter,
                env_mask, task.external],
        outputs=[task.spawn_robot, task.spawn_box, task.final_goal],
        device=task.spawn_robot.device)
