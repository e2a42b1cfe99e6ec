"""The task layer: corridors, goals, rewards, costs, terminations and observations on device.

:class:`TaskLayer` owns a :class:`~corridorpush.task_state.TaskArrays` and is called by ``Sim.step``
in this order (all on device, no host sync, graph-capturable)::

    task.compute(sim)            # geometry, goal flags, rewards, costs, terminations, sums
    # (the Sim snapshots episode sums of done envs, places them at task.spawn_* after)
    task.sample_spawn(env_mask)  # training envs: new spawn and final goal (external: kept)
    task.on_reset(sim, env_mask) # first corridor, history cleared, episode sums zeroed
    task.resample(sim)           # where goal_reached and not done: new sub-goal / next corridor
    task.observe(sim)            # geometry of the (new) corridor, actor frame + history, critic

``sim`` is the :class:`~corridorpush.state.SimArrays` of the step. Corridors and goals can be set
from outside with :meth:`TaskLayer.set_task` (host side, validated) for evaluation and missions.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch
import warp as wp

from .config import COST_NAMES, REWARD_NAMES, SimConfig, check_seed
from .curriculum import Curriculum
from .kernels import (corridor, corridor_tasks, costs, observations, rewards, task_sampling,
                      terminations)
from .state import SimArrays
from .task_state import TaskArrays, allocate_task_arrays

EPISODE_SUM_NAMES: tuple[str, ...] = REWARD_NAMES + COST_NAMES + ("r1_sum", "steps_outside")
"""Columns of ``TaskArrays.episode_sums``: each reward term * scale * policy_dt, each cost term,
then the sum of the (unscaled) r_1 term (r_1 share = r1_sum / episode steps) and the number of
steps with the robot or the box outside the corridor."""
R1_INDEX = REWARD_NAMES.index("r1_nav_obj")

AREA_TOL = 1.0e-8
"""set_task: a corridor with |signed area| <= AREA_TOL [m^2] has zero area."""
LENGTH_TOL = 1.0e-6
"""set_task: an edge shorter than LENGTH_TOL [m] has zero length; the last local goal must lie
within LENGTH_TOL of the final goal."""
CONVEX_TOL = 1.0e-9
"""set_task: a turn cross(e_k, e_k+1) < -CONVEX_TOL |e_k| |e_k+1| (a right turn) is not convex."""


@wp.kernel
def accumulate_episode_sums(
    # Model:
    reward_scale: wp.array(dtype=float),
    policy_dt: float,
    r1_index: int,
    # Data in:
    reward_terms: wp.array2d(dtype=float),
    cost_terms: wp.array2d(dtype=float),
    robot_inside: wp.array(dtype=float),
    box_inside: wp.array(dtype=float),
    # Data out:
    episode_sums_out: wp.array2d(dtype=float),
):
    """episode_sums_out (N, R + K + 2) += (scale_k term_k dt for k < R, cost_k, r_1, outside)."""
    env = wp.tid()
    nr = reward_terms.shape[1]
    nc = cost_terms.shape[1]
    for k in range(nr):
        episode_sums_out[env, k] += reward_scale[k] * reward_terms[env, k] * policy_dt
    for k in range(nc):
        episode_sums_out[env, nr + k] += cost_terms[env, k]
    episode_sums_out[env, nr + nc] += reward_terms[env, r1_index]
    # outside = 1 if the robot or the box is outside the corridor this step
    outside = 1.0 - robot_inside[env] * box_inside[env]
    episode_sums_out[env, nr + nc + 1] += outside


@wp.kernel
def clear_episode_sums(
    # Data in:
    env_mask: wp.array(dtype=int),
    # Data out:
    episode_sums_out: wp.array2d(dtype=float),
):
    """Zero the episode sums (N, C) of envs with env_mask = 1."""
    env, k = wp.tid()
    if env_mask[env] != 0:
        episode_sums_out[env, k] = 0.0


class TaskLayer:
    """Corridor task of ``num_envs`` envs on ``device``.

    Args:
        cfg: the simulation config (its ``corridor``, ``obs``, ``reward``, ``cost`` sections).
        num_envs: number of envs N.
        device: Warp device (``"cpu"``, ``"cuda:0"``).
        seed: base seed of every random draw of the task layer (salted per use).
    """

    def __init__(self, cfg: SimConfig, num_envs: int, device, seed: int = 0):
        if int(num_envs) < 1:
            raise ValueError(f"TaskLayer: num_envs = {num_envs} is outside the allowed range >= 1")
        check_seed(seed, "TaskLayer: ")
        cfg.corridor.validate()
        cfg.obs.validate()
        self.cfg = cfg
        self.num_envs = int(num_envs)
        self.device = wp.get_device(device)
        self.seed = int(seed)
        self.arrays: TaskArrays = allocate_task_arrays(
            self.num_envs, cfg.max_corridors, cfg.obs.history_length, len(REWARD_NAMES),
            len(COST_NAMES), self.device)
        self.curriculum = Curriculum(cfg.corridor, self.arrays.zeta, self.arrays.margin_range)
        self._reward_scale = rewards.prepare(cfg, self.device)  # the reward kernel's own table
        # the rng counter of the last SimArrays seen (sample_spawn gets no sim argument)
        self._rng_counter = wp.zeros(1, dtype=wp.int32, device=self.device)

    # ------------------------------------------------------------------------ the step
    def compute(self, sim: SimArrays) -> None:
        """Stage 2 of the step: corridor geometry and goal flags of the active corridor, then
        rewards, costs, terminations, and the episode sums."""
        self._rng_counter = sim.rng_counter
        self.compute_geometry(sim)
        corridor.launch_goal_flags(self.cfg.corridor, sim, self.arrays)
        rewards.launch_rewards(self.cfg, sim, self.arrays)
        costs.launch_costs(self.cfg, sim, self.arrays)
        terminations.launch_terminations(self.cfg, sim, self.arrays)
        costs.launch_fall_cost(self.cfg, sim, self.arrays)
        self.accumulate_episode_sums()

    def compute_geometry(self, sim: SimArrays) -> None:
        """edge_dist, edge_normal, robot_inside, box_inside of the active corridor."""
        corridor.launch_geometry(sim, self.arrays)

    def accumulate_episode_sums(self) -> None:
        """episode_sums += this step's weighted reward terms, costs, r_1 and 'outside' flag."""
        a = self.arrays
        wp.launch(accumulate_episode_sums, dim=self.num_envs,
                  inputs=[self._reward_scale, float(self.cfg.policy_dt), R1_INDEX,
                          a.reward_terms, a.cost_terms, a.robot_inside, a.box_inside],
                  outputs=[a.episode_sums], device=self.device)

    def sample_spawn(self, env_mask: wp.array, sim: SimArrays | None = None) -> None:
        """Training envs of ``env_mask`` ((N,) int32, 1 = reset) get a new spawn_robot, spawn_box
        and final_goal; external envs keep theirs. The rng counter is ``sim``'s, else the one of
        the last SimArrays passed to this layer."""
        if sim is not None:
            self._rng_counter = sim.rng_counter
        task_sampling.launch_sample_spawn(self.cfg.corridor, self.seed, self._rng_counter,
                                          env_mask, self.arrays)

    def on_reset(self, sim: SimArrays, env_mask: wp.array) -> None:
        """After the Sim placed the reset envs at their spawn: sequence index 0 and the first
        corridor (drawn for training envs, copied for external ones), history cleared, episode
        sums zeroed."""
        self._rng_counter = sim.rng_counter
        corridor_tasks.launch_reset_corridor(self.cfg.corridor, self.seed, sim, self.arrays,
                                             env_mask)
        wp.launch(clear_episode_sums, dim=self.arrays.episode_sums.shape, inputs=[env_mask],
                  outputs=[self.arrays.episode_sums], device=self.device)
        observations.launch_clear_history(self.arrays, env_mask)

    def resample(self, sim: SimArrays) -> None:
        """Command resampling where goal_reached and not done (new sub-goal and corridor for
        training envs, next corridor of the sequence for external envs)."""
        self._rng_counter = sim.rng_counter
        corridor_tasks.launch_resample_corridor(self.cfg.corridor, self.seed, sim, self.arrays)

    def observe(self, sim: SimArrays) -> None:
        """Vertex order (``obs.corridor_order``) and geometry of the (possibly new) corridor, then
        actor frame, history shift and critic obs. goal_reached / final_reached are left as
        compute() wrote them (the step's events). The order matters to the observations only
        (inside tests and costs do not depend on it), so compute() leaves it alone."""
        if self.cfg.obs.corridor_order == "push":
            corridor.launch_push_order(sim, self.arrays)
        self.compute_geometry(sim)
        observations.launch_observe(self.cfg, sim, self.arrays, self.seed)

    # ------------------------------------------------------------------------ external tasks
    def set_task(self, env_ids, corridor_vertices, goal, local_goals=None, robot_pose=None,
                 box_pos=None) -> None:
        """Give envs an explicit task (evaluation, missions); host side, outside the step.

        Args:
            env_ids: (n,) distinct env indices in [0, N).
            corridor_vertices: (n, 4, 2) or (n, S, 4, 2) env-local [m], each corridor a convex
                quadrilateral with non-zero area, vertices counter-clockwise; S <= max_corridors.
            goal: (n, 2) final goal [m].
            local_goals: (n, S, 2) local goal of each corridor [m]; default (S = 1 only) the final
                goal; the last must equal ``goal``.
            robot_pose: (n, 3) robot spawn (x, y, yaw) [m, m, rad]; default: keep the current one.
            box_pos: (n, 2) box spawn [m]; default: keep the current one.

        The envs become external: their resets replay this spawn and task (sequence index 0) and
        they switch to the next corridor when its local goal is reached. The active corridor and
        local goal are written now; bodies move at the env's next reset (done by the Sim).
        """
        ids = check_env_ids(env_ids, self.num_envs)
        v, g, lg, pose, box = _validate_task(ids, corridor_vertices, goal, local_goals, robot_pose,
                                            box_pos, self.cfg.max_corridors)
        s = v.shape[1]
        self._sync()
        t = self._device_views()
        idx = torch.as_tensor(ids, dtype=torch.long, device=t["seq_vertices"].device)

        def put(name, value, cols=None):
            x = torch.as_tensor(value, dtype=t[name].dtype, device=t[name].device).detach()
            if cols is None:
                t[name][idx] = x
            else:
                t[name][idx, cols] = x

        t["seq_vertices"][idx] = 0.0
        t["seq_goals"][idx] = 0.0
        put("seq_vertices", v, slice(0, s))
        put("seq_goals", lg, slice(0, s))
        put("seq_len", np.full(len(ids), s))
        put("seq_index", np.zeros(len(ids)))
        put("external", np.ones(len(ids)))
        put("final_goal", g)
        put("corridor", v[:, 0])
        put("local_goal", lg[:, 0])
        if pose is not None:
            put("spawn_robot", pose)
        if box is not None:
            put("spawn_box", box)
        self._sync()

    def clear_task(self, env_ids) -> None:
        """Return envs to training sampling (from their next reset on)."""
        ids = check_env_ids(env_ids, self.num_envs, "clear_task")
        self._sync()
        t = self._device_views()
        idx = torch.as_tensor(ids, dtype=torch.long, device=t["external"].device)
        t["external"][idx] = 0
        t["seq_len"][idx] = 1
        t["seq_index"][idx] = 0
        self._sync()

    def _sync(self) -> None:
        """Wait for Warp and torch work on the layer's device (host writes go through torch)."""
        wp.synchronize_device(self.device)
        if self.device.is_cuda:
            torch.cuda.synchronize(wp.device_to_torch(self.device))

    def _device_views(self) -> dict[str, torch.Tensor]:
        a = self.arrays
        names = ("seq_vertices", "seq_goals", "seq_len", "seq_index", "external", "final_goal",
                 "corridor", "local_goal", "spawn_robot", "spawn_box")
        return {n: wp.to_torch(getattr(a, n)) for n in names}

    # ------------------------------------------------------------------------ views and state
    def torch_views(self) -> dict[str, torch.Tensor]:
        """Zero-copy torch views for the evaluation harness (read them, do not write them):
        corridor (N, 4, 2), local_goal (N, 2), final_goal (N, 2), robot_inside (N,),
        box_inside (N,), seq_index (N,), seq_len (N,), goal_reached (N,), final_reached (N,),
        edge_dist (N, 3, 4), plus external (N,), spawn_robot (N, 3), spawn_box (N, 2) and
        episode_sums (N, len(EPISODE_SUM_NAMES))."""
        a = self.arrays
        names = ("corridor", "local_goal", "final_goal", "robot_inside", "box_inside",
                 "seq_index", "seq_len", "goal_reached", "final_reached", "edge_dist",
                 "external", "spawn_robot", "spawn_box", "episode_sums")
        return {n: wp.to_torch(getattr(a, n)) for n in names}

    def update_curriculum(self, share: float | None) -> int:
        """Once per learner iteration: see :meth:`Curriculum.update`. Returns the level."""
        return self.curriculum.update(share)

    def state_dict(self) -> dict[str, Any]:
        """Curriculum state (the layer's randomness is counter based: nothing else to save)."""
        return {"curriculum": self.curriculum.state_dict()}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.curriculum.load_state_dict(state["curriculum"])


# ------------------------------------------------------------------------------ set_task checks
def _to_numpy(x, name: str) -> np.ndarray:
    if isinstance(x, torch.Tensor):
        x = x.detach().cpu().numpy()
    try:
        return np.asarray(x, dtype=np.float64)
    except (TypeError, ValueError) as e:
        raise ValueError(f"set_task: {name} must be a numeric array ({e})") from None


def check_env_ids(env_ids, num_envs: int, owner: str = "set_task", allow_empty: bool = False,
                distinct: bool = True) -> np.ndarray:
    """(n,) int env indices in [0, num_envs) (``distinct``: no repeats; ``allow_empty``: n may be
    0), else a ValueError naming ``owner``'s ``env_ids``. Floats and bools are refused, not cast."""
    if isinstance(env_ids, torch.Tensor):
        env_ids = env_ids.detach().cpu().numpy()
    ids = np.atleast_1d(np.asarray(env_ids))
    if ids.size == 0 and allow_empty:
        return np.zeros(0, np.int64)
    if ids.ndim != 1 or ids.size == 0 or not np.issubdtype(ids.dtype, np.integer):
        raise ValueError(f"{owner}: env_ids must be a {'' if allow_empty else 'non-empty '}1-d "
                         f"array of integers, got shape {ids.shape} dtype {ids.dtype}")
    if ids.min() < 0 or ids.max() >= num_envs:
        raise ValueError(f"{owner}: env_ids must lie in the allowed range [0, {num_envs - 1}], "
                         f"got min {ids.min()} max {ids.max()}")
    if distinct and np.unique(ids).size != ids.size:
        raise ValueError(f"{owner}: env_ids must be distinct")
    return ids.astype(np.int64)


def _check_shape(x: np.ndarray, name: str, shape: tuple) -> None:
    if x.shape != shape:
        raise ValueError(f"set_task: {name} must have shape {shape}, got {x.shape}")
    if not np.all(np.isfinite(x)):
        raise ValueError(f"set_task: {name} must be finite (no NaN / inf)")


def _check_corridor(v: np.ndarray, where: str) -> None:
    """One corridor (4, 2): non-degenerate edges, non-zero area, counter-clockwise, convex."""
    e = np.roll(v, -1, axis=0) - v                        # e_k = v_{k+1} - v_k
    lengths = np.linalg.norm(e, axis=1)
    for k in range(4):
        if lengths[k] < LENGTH_TOL:
            raise ValueError(f"set_task: {where}: edge {k} (vertex {k} -> {(k + 1) % 4}) has zero "
                             f"length; a corridor needs 4 distinct vertices")
    # shoelace: A = 1/2 sum_k (x_k y_{k+1} - x_{k+1} y_k), > 0 for counter-clockwise order
    nxt = np.roll(v, -1, axis=0)
    area = 0.5 * float(np.sum(v[:, 0] * nxt[:, 1] - nxt[:, 0] * v[:, 1]))
    if abs(area) <= AREA_TOL:
        raise ValueError(f"set_task: {where}: zero area (signed area {area:.3g} m^2); a corridor "
                         "must be a convex quadrilateral with non-zero area")
    if area < 0:
        raise ValueError(f"set_task: {where}: vertices are clockwise (signed area {area:.3g} m^2); "
                         "give them in counter-clockwise order")
    e_next = np.roll(e, -1, axis=0)
    cross = e[:, 0] * e_next[:, 1] - e[:, 1] * e_next[:, 0]  # turn at vertex k + 1
    for k in range(4):
        if cross[k] < -CONVEX_TOL * lengths[k] * lengths[(k + 1) % 4]:
            raise ValueError(f"set_task: {where}: not convex (right turn at vertex {(k + 1) % 4})")


def _validate_task(ids, corridor_vertices, goal, local_goals, robot_pose, box_pos,
                   max_corridors: int):
    """Checked float32 arrays (v (n, S, 4, 2), goal (n, 2), local goals (n, S, 2), pose (n, 3) or
    None, box (n, 2) or None); a ValueError names the env and the failed check."""
    n = len(ids)
    v = _to_numpy(corridor_vertices, "corridor_vertices")
    if v.ndim == 3:
        v = v[:, None]
    if v.ndim != 4 or v.shape[0] != n or v.shape[2:] != (4, 2):
        raise ValueError(f"set_task: corridor_vertices must have shape ({n}, 4, 2) or "
                         f"({n}, S, 4, 2), got {np.shape(corridor_vertices)}")
    s = v.shape[1]
    if not 1 <= s <= max_corridors:
        raise ValueError(f"set_task: S = {s} corridors is outside the allowed range "
                         f"[1, {max_corridors}] (SimConfig.max_corridors)")
    _check_shape(v, "corridor_vertices", v.shape)
    for j in range(n):
        for c in range(s):
            _check_corridor(v[j, c], f"corridor_vertices[{j}] (env {ids[j]}), corridor {c}")
    g = _to_numpy(goal, "goal")
    _check_shape(g, "goal", (n, 2))
    if local_goals is None:
        if s > 1:
            raise ValueError(f"set_task: a sequence of {s} corridors needs local_goals of shape "
                             f"({n}, {s}, 2)")
        lg = g[:, None].copy()
    else:
        lg = _to_numpy(local_goals, "local_goals")
        _check_shape(lg, "local_goals", (n, s, 2))
        gap = np.linalg.norm(lg[:, -1] - g, axis=1)
        bad = np.nonzero(gap > LENGTH_TOL)[0]
        if bad.size:
            j = int(bad[0])
            raise ValueError(f"set_task: local_goals[{j}, -1] (env {ids[j]}) must equal goal[{j}] "
                             f"(the last corridor's local goal is the final goal), off by "
                             f"{gap[j]:.3g} m")
    pose = box = None
    if robot_pose is not None:
        pose = _to_numpy(robot_pose, "robot_pose")
        _check_shape(pose, "robot_pose", (n, 3))
    if box_pos is not None:
        box = _to_numpy(box_pos, "box_pos")
        _check_shape(box, "box_pos", (n, 2))
    f32 = np.float32
    return (v.astype(f32), g.astype(f32), lg.astype(f32),
            None if pose is None else pose.astype(f32), None if box is None else box.astype(f32))
