"""``corridorpush.Sim``: batched Go2 + box pushing on Newton (SolverMuJoCo), zero-copy torch views.

One policy step (50 Hz), all on device, captured in one graph (CUDA, and Warp's CPU graphs):

    actions -> shift a_t, a_{t-1}, a_{t-2}; pushes; disturbance draw
    4 x [ clear forces; PD torques (lag); disturbance force; collide (Newton, terrain probes);
          SolverMuJoCo step ]
    contact sensors -> gather SimArrays -> task.compute (corridor, rewards, costs, terminations)
    -> episode statistics of done envs -> reset done envs (spawn, FK, solver buffers, actuator
    draws) -> command resampling -> observations

Every output (``StepResult``) is a torch view of a Warp buffer that is rewritten in place at every
step: copy what you keep.
"""

from __future__ import annotations

import copy
from typing import Any

import numpy as np
import torch
import warp as wp

import newton

from . import scene as _scene
from .config import (ACTOR_FRAME_DIM, COST_NAMES, CRITIC_PRIV_DIM, REWARD_NAMES, SimConfig,
                     check_seed)
from .env import Observation, StepResult, host_arrays, resolve_device
from .kernels import actuation, gather, resets
from .kernels import stats as _stats
from .state import SimArrays, TorchState, allocate_sim_arrays, warp_fields
from .task import TaskLayer, check_env_ids
from .terrain_contacts import TerrainContacts


_DYNAMIC = ("_kp", "_kd", "_strength", "_offset", "_lag", "_disturbance")
"""Sim attributes (Warp arrays) that belong to a resumable state."""


class Sim:
    """Batched corridor-pushing simulation (implements :class:`corridorpush.env.VecEnv`).

    Args:
        cfg: the configuration tree (``SimConfig()``, the paper's defaults, if None).
        num_envs: number of parallel envs (overrides ``cfg.num_envs``), >= 1.
        device: Warp device, ``"cpu"`` or ``"cuda:0"`` (a ``torch.device`` works too).
        seed: seed of every random draw (scene parameters, terrain, tasks, noise).
        validate_actions: check actions for NaN/inf at every step (one host sync); the trainer
            turns it off, non-finite actions are then zeroed and counted in ``info``.
        use_graph: capture the step in a graph (default True; False runs the kernels eagerly).
    """

    def __init__(self, cfg: SimConfig | None = None, *, num_envs: int | None = None,
                 device: str = "cpu", seed: int = 0, validate_actions: bool = True,
                 use_graph: bool = True):
        cfg = copy.deepcopy(cfg) if cfg is not None else SimConfig()
        if num_envs is not None:
            if isinstance(num_envs, bool) or not isinstance(num_envs, (int, np.integer)):
                raise ValueError(f"num_envs must be an integer >= 1, got {num_envs!r}")
            cfg.num_envs = int(num_envs)
        cfg.validate()
        check_seed(seed)                     # before anything is built from it
        self.cfg = cfg
        self.num_envs = n = cfg.num_envs
        self.wp_device = resolve_device(device)
        self.device = torch.device("cpu" if self.wp_device.is_cpu else str(self.wp_device))
        self.seed = int(seed)
        self.validate_actions = validate_actions
        self.dt = cfg.policy_dt
        self.max_episode_length = cfg.max_episode_steps
        self.num_actions = 12
        self.cost_names = COST_NAMES
        self.reward_names = REWARD_NAMES
        self.num_actor_obs = cfg.obs.history_length * ACTOR_FRAME_DIM
        self.num_critic_obs = CRITIC_PRIV_DIM + ACTOR_FRAME_DIM

        with wp.ScopedDevice(self.wp_device):
            self._build(cfg, n)
        # CUDA: Warp runs on its own stream, torch on its current one. Order them with events
        # (no host sync): Warp waits for torch's pending writes (actions) before each step, and
        # torch waits for Warp's outputs after it.
        self._wp_stream = wp.get_stream(self.wp_device) if self.wp_device.is_cuda else None
        # (torch stream handle, its Warp wrapper): wrapped once, so that each wait re-records the
        # wrapper's cached event instead of creating a stream object and an event every step
        self._ts_cache = None
        self._use_graph = use_graph
        self._graph = None
        self._steps = 0

    def __repr__(self) -> str:
        c = self.cfg
        return (f"Sim(num_envs={self.num_envs}, device='{self.device}', terrain='{c.terrain.kind}', "
                f"terrain_contacts='{c.terrain_contacts}', seed={self.seed}, steps={self._steps})")

    # ------------------------------------------------------------------------------- build
    def _build(self, cfg: SimConfig, n: int) -> None:
        dev = self.wp_device
        sc = _scene.build_scene(cfg, n, dev, self.seed)
        self.scene, model = sc, sc.model
        g = np.zeros((n, 3), np.float32)
        g[:, 2] = sc.params.gravity
        model.set_gravity(g)
        self.model = model
        self._s0, self._s1 = model.state(), model.state()
        self.control = model.control()
        newton.eval_fk(model, model.joint_q, model.joint_qd, self._s0)
        self.pipeline = _scene.collision_pipeline(cfg, sc, n)
        self.contacts = self.pipeline.contacts()
        self._heights = wp.array(sc.terrain.heights, dtype=wp.float32)
        self._env_variant = wp.array(sc.terrain.env_variant, dtype=wp.int32)
        self.terrain_probes = TerrainContacts.for_scene(cfg, sc, self._heights, self._env_variant,
                                                        self.contacts)
        self.solver = newton.solvers.SolverMuJoCo(
            model, use_mujoco_contacts=False, njmax=cfg.njmax, nconmax=cfg.nconmax,
            iterations=cfg.solver_iterations, ls_iterations=cfg.solver_ls_iterations,
            cone=cfg.solver_cone, impratio=cfg.solver_impratio,
            integrator=cfg.solver_integrator)
        if cfg.quiet_solver:
            _scene.quiet_solver(self.solver)
        # contact sensors: forces on the sensed robot shapes; trunk/head against the ground
        names = _scene.SENSED_SHAPES
        sensed = np.stack([sc.shape_index[k] for k in names], axis=1)  # (N, 19)
        ground = sorted(sc.ground_shape.tolist())
        self._sensor = newton.sensors.SensorContact(
            model, sensing_shapes=sorted(sensed.ravel().tolist()), measure_total=True,
            request_contact_attributes=False)
        self._base_sensor = newton.sensors.SensorContact(
            model, sensing_shapes=sorted(sensed[:, :3].ravel().tolist()),
            counterpart_shapes=ground, measure_total=False, request_contact_attributes=False)
        robot_shapes = sorted(s for (lo, hi) in sc.robot_shape_range for s in range(lo, hi))
        self._box_sensor = newton.sensors.SensorContact(
            model, sensing_shapes=sorted(sc.box_shape.tolist()), counterpart_shapes=robot_shapes,
            measure_total=False, request_contact_attributes=False)
        kinds = (self._sensor.solver_observable_kinds | self._base_sensor.solver_observable_kinds
                 | self._box_sensor.solver_observable_kinds)
        self._observables = self.solver.observables(kinds=kinds, contacts=self.contacts)
        row_of = {s: r for r, s in enumerate(self._sensor.sensing_indices)}
        rows = np.vectorize(row_of.__getitem__)(sensed).astype(np.int32)
        self._sensed_rows = wp.array(rows, dtype=wp.int32)
        # per-shape kind for obstacle contacts: 1 robot, 2 box, 4 obstacle
        kind = np.zeros(model.shape_count, np.int32)
        for (a, b) in sc.robot_shape_range:
            kind[a:b] = 1
        kind[sc.box_shape] = 2
        kind[sc.obstacle_shapes.ravel()] = 4
        self._shape_kind = wp.array(kind, dtype=wp.int32)
        self._has_obstacles = sc.obstacle_shapes.size > 0
        self.env_origins_wp = wp.zeros(n, dtype=wp.vec3)
        self.env_origins = wp.to_torch(self.env_origins_wp)
        # SimArrays and constants
        self.arrays = a = allocate_sim_arrays(n, dev)
        from corridorpush.robots import joint_limits

        lim = joint_limits()
        a.joint_lower.assign(lim.lower.astype(np.float32))
        a.joint_upper.assign(lim.upper.astype(np.float32))
        a.joint_vel_limit.assign(lim.velocity.astype(np.float32))
        a.joint_torque_limit.assign(lim.effort.astype(np.float32))
        a.default_joint_pos.assign(np.asarray(cfg.default_joint_pos, np.float32))
        a.box_mass.assign(sc.params.box_mass)
        a.box_com.assign(sc.params.box_com)
        a.box_size.assign(sc.params.box_size)
        scale = np.full(12, cfg.action_scale, np.float32)
        scale[0::3] *= cfg.hip_scale_reduction
        self._action_scale = wp.array(scale, dtype=wp.float32)
        self._body_com = model.body_com
        # actuator randomisation and perturbations
        self._kp = wp.zeros((n, 12), dtype=wp.float32)
        self._kd = wp.zeros((n, 12), dtype=wp.float32)
        self._strength = wp.zeros((n, 12), dtype=wp.float32)
        self._offset = wp.zeros((n, 12), dtype=wp.float32)
        self._lag = wp.zeros(n, dtype=wp.int32)
        self._disturbance = wp.zeros(n, dtype=wp.vec3)
        self._action_in = wp.zeros((n, 12), dtype=wp.float32)
        self._action_in_t = wp.to_torch(self._action_in)
        self._bad_action = wp.zeros(1, dtype=wp.int32)
        # reset masks
        self._env_mask = wp.zeros(n, dtype=wp.int32)
        self._art_mask = wp.zeros(2 * n, dtype=wp.bool)
        self._world_mask = wp.zeros(n + 1, dtype=wp.bool)
        self._obstacle_contact = wp.zeros(n, dtype=wp.float32)
        self._robot_box_force = wp.zeros(n, dtype=wp.float32)
        # task layer and statistics
        self.task = TaskLayer(cfg, n, dev, self.seed)
        self.stats = _stats.EpisodeStats(n, len(REWARD_NAMES), len(COST_NAMES), dev,
                                         level=self.task.curriculum.level)
        self.state = TorchState(a)
        self._make_result()

    def _make_result(self) -> None:
        t = self.task.arrays
        self._done_b = wp.zeros(self.num_envs, dtype=wp.bool)
        self._timeout_b = wp.zeros(self.num_envs, dtype=wp.bool)
        self._fall_b = wp.zeros(self.num_envs, dtype=wp.bool)
        obs = Observation(actor=wp.to_torch(t.actor_obs), critic=wp.to_torch(t.critic_obs))
        rt, ct = wp.to_torch(t.reward_terms), wp.to_torch(t.cost_terms)
        terms = {nm: rt[:, i] for i, nm in enumerate(REWARD_NAMES)}
        terms.update({nm: ct[:, i] for i, nm in enumerate(COST_NAMES)})
        info: dict[str, Any] = {
            "terms": terms,
            "episode": self.stats.episode_views(REWARD_NAMES, COST_NAMES),
            "obstacle_contact": wp.to_torch(self._obstacle_contact),
            "robot_box_force": wp.to_torch(self._robot_box_force),
            "fall": wp.to_torch(self._fall_b),
            "diverged": wp.to_torch(t.diverged),
            "num_diverged": wp.to_torch(self.stats.diverged_total),
            "num_bad_actions": wp.to_torch(self._bad_action),
            "curriculum_level": wp.to_torch(self.stats.level),
        }
        self._result = StepResult(obs=obs, reward=wp.to_torch(t.reward),
                                  cost=ct, done=wp.to_torch(self._done_b),
                                  time_out=wp.to_torch(self._timeout_b), info=info)
        self.task_view = self.task.torch_views()

    # ------------------------------------------------------------------------------- API
    def _torch_stream(self):
        """torch's current stream as a Warp stream (wrapped once per torch stream)."""
        ts = torch.cuda.current_stream(self.device)
        if self._ts_cache is None or self._ts_cache[0] != ts.cuda_stream:
            self._ts_cache = (ts.cuda_stream, wp.stream_from_torch(ts))
        return self._ts_cache[1]

    # Warp's ``Stream.wait_stream`` records and waits on an event with no context guard of its
    # own: where no CUDA context is current on the thread (e.g. before torch has launched
    # anything) both driver calls fail with CUDA error 201 and the streams are not ordered (seen
    # on an H200). So each wait makes the device's context current itself.
    def _warp_waits_torch(self) -> None:
        if self._wp_stream is not None:
            with self.wp_device.context_guard:
                self._wp_stream.wait_stream(self._torch_stream())

    def _torch_waits_warp(self) -> None:
        if self._wp_stream is not None:
            with self.wp_device.context_guard:
                self._torch_stream().wait_stream(self._wp_stream)

    def reset(self) -> Observation:
        """Reset every env (new spawn, task and actuator draws); returns the first observation."""
        self._warp_waits_torch()
        with wp.ScopedDevice(self.wp_device):
            self._env_mask.fill_(1)
            self._art_mask.fill_(True)
            self._world_mask.fill_(True)
            self._sense()
            self._reset_masked()
            self.task.observe(self.arrays)
        self._torch_waits_warp()
        return self._result.obs

    def randomize_episode_steps(self) -> None:
        """Spread the envs over the episode: episode_step ~ U{0, ..., max_episode_length - 1}
        (seeded). Trainers call it once after ``reset()`` so that episodes do not all end on the
        same step (rsl_rl's ``init_at_random_ep_len``); evaluation does not."""
        rng = np.random.default_rng(self.seed + 15485863)
        steps = rng.integers(0, self.max_episode_length, self.num_envs).astype(np.int32)
        wp.synchronize_device(self.wp_device)
        self.arrays.episode_step.assign(steps)

    def step(self, actions: torch.Tensor) -> StepResult:
        """Advance every env one policy step (decimation physics steps); done envs reset inside."""
        self._check_actions(actions)
        self._action_in_t.copy_(actions.detach())   # a policy's output outside no_grad: no graph
        self._warp_waits_torch()
        with wp.ScopedDevice(self.wp_device):
            if not self._use_graph:
                self._step_body()
            elif self._graph is None:
                self._step_body()  # warm-up: compiles every kernel before capture
                with wp.ScopedCapture(device=self.wp_device) as cap:
                    self._step_body()
                self._graph = cap.graph
            else:
                wp.capture_launch(self._graph)
        self._torch_waits_warp()
        self._steps += 1
        if self.validate_actions and int(self._bad_action.numpy()[0]) != 0:
            self._bad_action.zero_()
            raise ValueError("actions contain NaN or inf (allowed: finite float32 values)")
        if self.cfg.corridor.curriculum and self._steps % 24 == 0:
            share = self.stats.pop_r1_share()
            level = self.task.update_curriculum(share)
            self.stats.level.fill_(level)
        return self._result

    def set_task(self, env_ids, corridor_vertices, goal, local_goals=None, robot_pose=None,
                 box_pos=None, reset: bool = True) -> Observation | None:
        """Explicit task for ``env_ids`` (see :meth:`TaskLayer.set_task`); with ``reset`` those envs
        are placed at their spawn now and start a new episode."""
        self.task.set_task(env_ids, corridor_vertices, goal, local_goals, robot_pose, box_pos)
        if reset:
            return self.reset_envs(env_ids)
        return None

    def clear_task(self, env_ids) -> None:
        self.task.clear_task(env_ids)

    def reset_envs(self, env_ids) -> Observation:
        """Reset the given envs now (outside the step); others are untouched. ``env_ids``: int
        indices in [0, num_envs) (a list, array or tensor; repeats count once; empty: none)."""
        ids = np.unique(check_env_ids(env_ids, self.num_envs, "reset_envs", allow_empty=True,
                                    distinct=False))
        mask = np.zeros(self.num_envs, np.int32)
        mask[ids] = 1
        self._warp_waits_torch()
        with wp.ScopedDevice(self.wp_device):
            self._env_mask.assign(mask)
            self._art_mask.assign(np.repeat(mask, 2).astype(bool))
            self._world_mask.assign(np.append(mask, 0).astype(bool))
            self._reset_masked()
            self.task.observe(self.arrays)
        self._torch_waits_warp()
        return self._result.obs

    def numpy(self, copy: bool | None = True) -> dict[str, np.ndarray]:
        """The state, task views and last result as NumPy arrays (for notebooks and plots):
        ``copy=True`` host copies (a snapshot), ``None`` views of the Sim's own buffers on the
        CPU (every step rewrites them) and copies on CUDA, ``False`` views or an error
        (:func:`corridorpush.env.host_arrays`)."""
        wp.synchronize_device(self.wp_device)
        r = self._result
        return host_arrays({**self.state.as_dict(), **self.task_view, "reward": r.reward,
                            "cost": r.cost, "done": r.done, "time_out": r.time_out,
                            "actor_obs": r.obs.actor, "critic_obs": r.obs.critic}, copy)

    def state_dict(self) -> dict[str, Any]:
        """Everything a resumed run needs to continue exactly: curriculum, step count, and the
        full dynamic state (Newton joint state, MuJoCo's warm start, actuator draws, action
        history, task buffers, episode sums, RNG counter) as host arrays."""
        wp.synchronize_device(self.wp_device)
        arrays = self._resumable_arrays()
        return {"task": self.task.state_dict(), "steps": self._steps, "num_envs": self.num_envs,
                "arrays": {k: v.numpy().copy() for k, v in arrays.items()}}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.task.load_state_dict(state["task"])
        self._steps = int(state.get("steps", 0))
        self.stats.level.fill_(int(self.task.curriculum.level))
        saved = state.get("arrays")
        if saved is None:  # curriculum-only state (older checkpoints)
            return
        if int(state.get("num_envs", -1)) != self.num_envs:
            raise ValueError(f"state_dict holds {state.get('num_envs')} envs, this Sim has "
                             f"{self.num_envs} (num_envs must match to restore the physics)")
        arrays = self._resumable_arrays()
        with wp.ScopedDevice(self.wp_device):
            for k, a in arrays.items():
                if k in saved:
                    a.assign(saved[k])
            newton.eval_fk(self.model, self._s0.joint_q, self._s0.joint_qd, self._s0)
            self._s1.assign(self._s0)

    # ------------------------------------------------------------------------------- internals
    def _resumable_arrays(self) -> dict[str, wp.array]:
        """The Warp arrays of the dynamic state, by checkpoint key (see state_dict)."""
        arrays = {f"task.{k}": v for k, v in warp_fields(self.task.arrays).items()}
        arrays.update({f"sim.{k}": v for k, v in warp_fields(self.arrays).items()})
        arrays.update({k: getattr(self, k) for k in _DYNAMIC})
        arrays["joint_q"], arrays["joint_qd"] = self._s0.joint_q, self._s0.joint_qd
        d = getattr(self.solver, "mjw_data", None)
        if d is not None and hasattr(d, "qacc_warmstart"):
            arrays["qacc_warmstart"] = d.qacc_warmstart
        return arrays

    def _check_actions(self, actions) -> None:
        if not isinstance(actions, torch.Tensor):
            raise ValueError(f"actions must be a torch.Tensor of shape ({self.num_envs}, 12), got "
                             f"{type(actions).__name__}")
        if tuple(actions.shape) != (self.num_envs, 12):
            raise ValueError(f"actions must have shape ({self.num_envs}, 12), got "
                             f"{tuple(actions.shape)}")
        if actions.dtype != torch.float32:
            raise ValueError(f"actions must be float32, got {actions.dtype}")
        if actions.device != self.device:
            raise ValueError(f"actions must be on device {self.device}, got {actions.device}")

    def _reset_masked(self) -> None:
        """Place the envs of ``_env_mask`` at their spawn and start their episodes."""
        a, m, cfg = self.arrays, self.model, self.cfg
        t = self.task.arrays
        self.task.sample_spawn(self._env_mask, a)
        wp.launch(resets.write_reset_state, dim=self.num_envs,
                  inputs=[_scene.COORDS_PER_WORLD, _scene.DOFS_PER_WORLD, cfg.spawn_height,
                          a.default_joint_pos, self.env_origins_wp, self._heights,
                          self._env_variant, self.scene.terrain.half_size, a.box_size,
                          self._env_mask, t.spawn_robot, t.spawn_box],
                  outputs=[self._s0.joint_q, self._s0.joint_qd, a.episode_step])
        newton.eval_fk(m, self._s0.joint_q, self._s0.joint_qd, self._s0, mask=self._art_mask)
        self.solver.reset(self._s0, self._world_mask, flags=0)
        r = cfg.rand
        wp.launch(actuation.draw_actuator_params, dim=(self.num_envs, 12),
                  inputs=[self.seed, wp.vec2(*r.kp), wp.vec2(*r.kd), wp.vec2(*r.motor_strength),
                          wp.vec2(*r.motor_offset), wp.vec2(*r.actuation_lag), cfg.dt,
                          cfg.decimation - 1, self._env_mask, a.rng_counter],
                  outputs=[self._kp, self._kd, self._strength, self._offset, self._lag])
        self._zero_actions_masked()
        self._disturb()
        self._gather()
        self.task.on_reset(a, self._env_mask)

    def _zero_actions_masked(self) -> None:
        a = self.arrays
        wp.launch(_stats.zero_masked_rows, dim=(self.num_envs, 12), inputs=[self._env_mask],
                  outputs=[a.actions, a.last_actions, a.last_last_actions])

    def _disturb(self) -> None:
        r, cfg = self.cfg.rand, self.cfg
        wp.launch(resets.update_disturbance, dim=self.num_envs,
                  inputs=[self.seed, int(round(r.disturbance_interval_s / cfg.policy_dt)),
                          wp.vec2(*r.disturbance_force), self.arrays.episode_step,
                          self.arrays.rng_counter], outputs=[self._disturbance])

    def _sense(self) -> None:
        """Contact sensors from the last solver step (once per policy step)."""
        self._sensor.update(self._s0, self.contacts, observables=self._observables)
        self._base_sensor.update(self._s0, self.contacts, observables=self._observables)
        self._box_sensor.update(self._s0, self.contacts, observables=self._observables)
        wp.launch(_stats.sum_rows_norm, dim=self.num_envs,
                  inputs=[self._box_sensor.force_matrix], outputs=[self._robot_box_force])

    def _gather(self) -> None:
        """Newton state + the sensors' last readings -> SimArrays (after physics, and again
        after resets have moved bodies; the contact readings are not recomputed for that)."""
        a = self.arrays
        wp.launch(gather.gather_state, dim=self.num_envs,
                  inputs=[_scene.BODIES_PER_WORLD, _scene.COORDS_PER_WORLD,
                          _scene.DOFS_PER_WORLD, _scene.BOX_BODY, self._body_com,
                          self.env_origins_wp, self._heights, self._env_variant,
                          self.scene.terrain.half_size, self._sensed_rows, self._s0.body_q,
                          self._s0.body_qd, self._s0.joint_q, self._s0.joint_qd,
                          self._sensor.total_force, self._base_sensor.force_matrix],
                  outputs=[a.base_pos, a.base_quat, a.base_lin_vel, a.base_ang_vel, a.joint_pos,
                           a.joint_vel, a.box_pos, a.box_quat, a.box_lin_vel, a.box_ang_vel,
                           a.foot_pos, a.foot_vel, a.foot_contact_force, a.leg_contact,
                           a.base_contact, a.terrain_height, a.foot_terrain_height])

    def _collide(self, state: newton.State) -> None:
        """This state's contacts: Newton's pipeline, then the terrain probes' (if on)."""
        self.pipeline.collide(state, self.contacts)
        if self.terrain_probes is not None:
            self.terrain_probes.append(state)

    def _physics(self) -> None:
        cfg, a, r = self.cfg, self.arrays, self.cfg.rand
        s0, s1 = self._s0, self._s1
        for i in range(cfg.decimation):
            src, dst = (s0, s1) if i % 2 == 0 else (s1, s0)
            src.clear_forces()
            wp.launch(actuation.compute_torques, dim=(self.num_envs, 12),
                      inputs=[_scene.COORDS_PER_WORLD, _scene.DOFS_PER_WORLD, 7, 6,
                              a.default_joint_pos, self._action_scale, a.joint_torque_limit, i,
                              a.actions, a.last_actions, self._lag, self._kp, self._kd,
                              self._strength, self._offset, src.joint_q, src.joint_qd],
                      outputs=[self.control.joint_f, a.joint_torque])
            if r.disturbance_force[1] > 0.0:
                wp.launch(resets.apply_disturbance, dim=self.num_envs,
                          inputs=[_scene.BODIES_PER_WORLD, self._disturbance],
                          outputs=[src.body_f])
            self._collide(src)
            self.solver.step(src, dst, self.control, self.contacts, cfg.dt,
                             observables=self._observables)
        if cfg.decimation % 2 == 1:
            s0.assign(s1)

    def _step_body(self) -> None:
        """The captured policy step (no host synchronisation, no allocation)."""
        cfg, a, t, r = self.cfg, self.arrays, self.task.arrays, self.cfg.rand
        n = self.num_envs
        wp.launch(resets.advance_counters, dim=n, outputs=[a.episode_step, a.rng_counter])
        wp.launch(actuation.shift_actions, dim=(n, 12), inputs=[self._action_in],
                  outputs=[a.actions, a.last_actions, a.last_last_actions, self._bad_action])
        if r.push_velocity[1] > 0.0:
            wp.launch(resets.apply_pushes, dim=n,
                      inputs=[self.seed, int(round(r.push_interval_s / cfg.policy_dt)),
                              wp.vec2(*r.push_velocity), _scene.DOFS_PER_WORLD, a.episode_step,
                              a.rng_counter], outputs=[self._s0.joint_qd])
        self._disturb()
        self._physics()
        self._sense()
        self._gather()
        if self._has_obstacles:
            self._obstacle_contact.zero_()
            wp.launch(gather.flag_obstacle_contacts, dim=self.contacts.rigid_contact_max,
                      inputs=[self._shape_kind, self.model.shape_world,
                              self.contacts.rigid_contact_count, self.contacts.rigid_contact_shape0,
                              self.contacts.rigid_contact_shape1],
                      outputs=[self._obstacle_contact])
        self.task.compute(a)
        self.stats.record(t, a.episode_step)
        wp.launch(resets.make_reset_masks, dim=n, inputs=[t.done],
                  outputs=[self._env_mask, self._art_mask, self._world_mask])
        wp.launch(_stats.write_flags, dim=n, inputs=[t.done, t.time_out, t.terminated],
                  outputs=[self._done_b, self._timeout_b, self._fall_b])
        self._reset_masked()
        self.task.resample(a)
        self.task.observe(a)
