"""Cost terms (Tables VI-VII) as Warp kernels, one ``wp.func`` per term.

Each cost goes into its own column of ``task.cost_terms`` (config.COST_NAMES order), multiplied by
its Table VII scale (``cfg.cost.scales``):

* safe_corridor:     ``c = 1 - robot_inside`` (binary, from the corridor stage's half-plane test);
  with ``cost.corridor_buffer`` b > 0 also 1 where ``max_i d_i(p_r) > -b`` (closer than b to an
  edge, from the stage's signed edge distances)
* box_safe_corridor: ``c = 1 - box_inside``, the same with the box centre
* pos_limit:   ``sum_i I(q_i < m_i - t h_i or q_i > m_i + t h_i)``, ``m = (lo + hi) / 2``,
  ``h = (hi - lo) / 2``, ``t = pos_limit_target`` (0.9: the soft range is 90 % of the range about
  its middle, legged_gym's soft_dof_pos_limit); a joint exactly on the soft limit does not count.
* vel_limit:    ``sum_i I(|qdot_i| > vel_limit_target * qdot_max_i)``
* torque_limit: ``sum_i I(|tau_i| > torque_limit_target * tau_max_i)``

The activation thresholds ``d_k`` of Table VII are the learner's (J_ck <= d_k), not applied here.

Terminal cost (``add_fall_cost``, after the terminations): at the step an episode ends in a fall
or a base contact (terminated, not diverged), ``cost.fall_cost`` times the scale is added to
safe_corridor and box_safe_corridor, so that falling is no way out of the corridor costs.
"""

from __future__ import annotations

import numpy as np
import warp as wp

from corridorpush.config import COST_NAMES, SimConfig
from corridorpush.state import SimArrays
from corridorpush.task_state import TaskArrays

NUM_COSTS = len(COST_NAMES)
_K = {n: k for k, n in enumerate(COST_NAMES)}
C_CORRIDOR = _K["safe_corridor"]
C_BOX = _K["box_safe_corridor"]
C_POS = _K["pos_limit"]
C_VEL = _K["vel_limit"]
C_TORQUE = _K["torque_limit"]


@wp.func
def outside_cost(inside: float) -> float:
    """I(point not in corridor) = 1 - inside [-]."""
    return 1.0 - inside


@wp.func
def buffered_outside_cost(inside: float, edge_dist: wp.array3d(dtype=float), i: int, row: int,
                          buffer: float) -> float:
    """1 outside the corridor or closer than ``buffer`` [m] to one of its edges, else 0 [-].
    ``edge_dist[i, row]``: signed distances of the point (row 0 robot, 1 box) to the 4 edges."""
    c = outside_cost(inside)
    if buffer > 0.0:
        for e in range(4):
            if not (edge_dist[i, row, e] <= -buffer):     # a NaN distance counts too
                c = 1.0
    return c


@wp.func
def pos_limit_cost(q: wp.array2d(dtype=float), lower: wp.array(dtype=float),
                   upper: wp.array(dtype=float), target: float, i: int) -> float:
    """Number of joints outside the soft range [m - t h, m + t h] [-]."""
    n = float(0.0)
    for j in range(12):
        m = 0.5 * (lower[j] + upper[j])        # middle of the range
        h = 0.5 * (upper[j] - lower[j])        # half range
        if q[i, j] < m - target * h or q[i, j] > m + target * h:
            n += 1.0
    return n


@wp.func
def abs_limit_cost(x: wp.array2d(dtype=float), limit: wp.array(dtype=float), target: float,
                   i: int) -> float:
    """Number of joints with |x_j| > target * limit_j [-] (velocity or torque)."""
    n = float(0.0)
    for j in range(12):
        if wp.abs(x[i, j]) > target * limit[j]:
            n += 1.0
    return n


@wp.kernel
def compute_cost_terms(
    # Model:
    scales: wp.array(dtype=float),
    pos_target: float,
    vel_target: float,
    torque_target: float,
    joint_lower: wp.array(dtype=float),
    joint_upper: wp.array(dtype=float),
    joint_vel_limit: wp.array(dtype=float),
    joint_torque_limit: wp.array(dtype=float),
    corridor_buffer: float,
    # Data in:
    robot_inside_in: wp.array(dtype=float),
    box_inside_in: wp.array(dtype=float),
    edge_dist_in: wp.array3d(dtype=float),
    joint_pos_in: wp.array2d(dtype=float),
    joint_vel_in: wp.array2d(dtype=float),
    joint_torque_in: wp.array2d(dtype=float),
    # Data out:
    cost_terms_out: wp.array2d(dtype=float),
):
    """Scaled cost of each constraint (N, K), column per config.COST_NAMES."""
    i = wp.tid()
    out = cost_terms_out
    b = corridor_buffer
    out[i, C_CORRIDOR] = scales[C_CORRIDOR] * buffered_outside_cost(robot_inside_in[i],
                                                                    edge_dist_in, i, 0, b)
    out[i, C_BOX] = scales[C_BOX] * buffered_outside_cost(box_inside_in[i], edge_dist_in, i, 1, b)
    out[i, C_POS] = scales[C_POS] * pos_limit_cost(joint_pos_in, joint_lower, joint_upper,
                                                   pos_target, i)
    out[i, C_VEL] = scales[C_VEL] * abs_limit_cost(joint_vel_in, joint_vel_limit, vel_target, i)
    out[i, C_TORQUE] = scales[C_TORQUE] * abs_limit_cost(joint_torque_in, joint_torque_limit,
                                                         torque_target, i)


_CACHE: dict[tuple, wp.array] = {}


def prepare(cfg: SimConfig, device) -> wp.array:
    """The (K,) cost scale array of ``cfg.cost`` on ``device`` (built once, then cached)."""
    c = cfg.cost
    scales = tuple(float(s) for s in c.scales)
    # the targets are in the key only so that a changed config is validated again
    key = (str(wp.get_device(device)), scales, float(c.pos_limit_target),
           float(c.vel_limit_target), float(c.torque_limit_target), float(c.corridor_buffer))
    a = _CACHE.get(key)
    if a is None:
        cfg.cost.validate()
        a = wp.array(np.asarray(scales, dtype=np.float32), dtype=wp.float32, device=device)
        _CACHE[key] = a
    return a


def launch_costs(cfg: SimConfig, sim: SimArrays, task: TaskArrays):
    """Fill ``task.cost_terms`` (N, K) from the corridor flags and the joint state."""
    n = sim.base_pos.shape[0]
    if task.cost_terms.shape != (n, NUM_COSTS):
        raise ValueError(f"task.cost_terms has shape {task.cost_terms.shape}; needs "
                         f"({n}, {NUM_COSTS}) (config.COST_NAMES)")
    dev = sim.base_pos.device
    scales = prepare(cfg, dev)
    c, s = cfg.cost, sim
    wp.launch(compute_cost_terms, dim=n, device=dev,
              inputs=[scales, float(c.pos_limit_target), float(c.vel_limit_target),
                      float(c.torque_limit_target), s.joint_lower, s.joint_upper,
                      s.joint_vel_limit, s.joint_torque_limit, float(c.corridor_buffer),
                      task.robot_inside, task.box_inside, task.edge_dist,
                      s.joint_pos, s.joint_vel, s.joint_torque],
              outputs=[task.cost_terms])


@wp.kernel
def add_fall_cost(
    # Model:
    scales: wp.array(dtype=float),
    fall_cost: float,
    # Data in:
    terminated_in: wp.array(dtype=wp.int32),
    diverged_in: wp.array(dtype=wp.int32),
    # Data out:
    cost_terms_out: wp.array2d(dtype=float),
):
    """cost_terms[i, corridor costs] += scale * fall_cost where env i fell this step."""
    i = wp.tid()
    if terminated_in[i] != 0 and diverged_in[i] == 0:
        cost_terms_out[i, C_CORRIDOR] += scales[C_CORRIDOR] * fall_cost
        cost_terms_out[i, C_BOX] += scales[C_BOX] * fall_cost


def launch_fall_cost(cfg: SimConfig, sim: SimArrays, task: TaskArrays):
    """The terminal cost of a fall (after ``launch_terminations``); nothing if it is 0."""
    if cfg.cost.fall_cost == 0.0:
        return
    dev = sim.base_pos.device
    wp.launch(add_fall_cost, dim=sim.base_pos.shape[0], device=dev,
              inputs=[prepare(cfg, dev), float(cfg.cost.fall_cost), task.terminated,
                      task.diverged],
              outputs=[task.cost_terms])
