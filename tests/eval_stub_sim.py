"""A stand-in for ``corridorpush.Sim`` used by the evaluation tests: the same attributes and the
same step order as the real Sim (docs/DESIGN.md, the task-layer step order), but the robot and box
follow a script instead of physics.

Step order replicated: move (script) -> geometry for the active corridor (inside flags, corridor
costs, local goal reached) -> terminations (scripted falls, time-out) -> reset done envs to their
spawn (seq_index 0) -> advance the sequence where the local goal was reached and the env is not
done -> geometry again for the (possibly new) corridor. ``task_view`` shows the state after the
last stage; ``info["terms"]`` the costs of the first geometry stage.
"""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import torch

from corridorpush.config import COST_NAMES, REWARD_NAMES
from corridorpush.env import Observation, StepResult
from corridorpush.evaluation.planner import is_ccw_convex, points_inside


class StubSim:
    """``script(sim, k) -> (base_xy (N, 2), box_xy (N, 2), fall (N,) bool, contact (N,))`` gives
    the state of every env after its episode step ``k`` (N,) (1-based); None keeps the spawn.
    The script may read the task the env was given: ``sim.spawn_robot``, ``sim.spawn_box``,
    ``sim.goals`` (N, S, 2 local goals), ``sim.task_view["seq_len"]``."""

    def __init__(self, cfg, num_envs, device="cpu", seed=0, script=None):
        self.cfg, self.num_envs, self.device = cfg, int(num_envs), torch.device(device)
        self.dt = cfg.policy_dt
        self.script = script
        self.cost_names, self.reward_names = COST_NAMES, REWARD_NAMES
        n = self.num_envs
        self.state = SimpleNamespace(
            base_pos=torch.zeros((n, 3)), base_quat=torch.tensor([[0.0, 0, 0, 1]] * n),
            box_pos=torch.zeros((n, 3)), box_quat=torch.tensor([[0.0, 0, 0, 1]] * n),
            joint_pos=torch.zeros((n, 12)))
        self.task_view = {"robot_inside": torch.zeros(n), "box_inside": torch.zeros(n),
                          "seq_index": torch.zeros(n, dtype=torch.int32),
                          "seq_len": torch.ones(n, dtype=torch.int32)}
        self.corr = np.tile(np.array([[-50, -50], [50, -50], [50, 50], [-50, 50.0]]), (n, 1, 1, 1))
        self.goals = np.zeros((n, 1, 2))
        self.spawn_robot = np.zeros((n, 3))
        self.spawn_box = np.zeros((n, 2))
        self.step_count = np.zeros(n, dtype=int)
        self.set_task_calls = []
        self.env_origins = torch.zeros((n, 3))

    # --- task
    def set_task(self, env_ids, corridor_vertices, goal, local_goals=None, robot_pose=None,
                 box_pos=None):
        ids = np.asarray(env_ids)
        c = np.asarray(corridor_vertices, dtype=np.float64)
        c = c[:, None] if c.ndim == 3 else c
        lg = np.asarray(goal, float)[:, None] if local_goals is None else np.asarray(local_goals)
        assert c.shape[1] <= self.cfg.max_corridors, "sequence longer than max_corridors"
        assert lg.shape[:2] == c.shape[:2]
        assert np.allclose(lg[:, -1], goal), "the last local goal must be the goal"
        for row in c.reshape(-1, 4, 2):
            assert is_ccw_convex(row), "corridor must be CCW and convex"
        s = max(self.corr.shape[1], c.shape[1])
        if s > self.corr.shape[1]:  # widen the per-env storage
            pad = s - self.corr.shape[1]
            self.corr = np.concatenate([self.corr, np.repeat(self.corr[:, -1:], pad, 1)], 1)
            self.goals = np.concatenate([self.goals, np.repeat(self.goals[:, -1:], pad, 1)], 1)
        for k, e in enumerate(ids):
            sl = c.shape[1]
            self.corr[e, :sl], self.corr[e, sl:] = c[k], c[k, -1]
            self.goals[e, :sl], self.goals[e, sl:] = lg[k], lg[k, -1]
            self.task_view["seq_len"][e] = sl
        if robot_pose is not None:
            self.spawn_robot[ids] = robot_pose
        if box_pos is not None:
            self.spawn_box[ids] = box_pos
        self.set_task_calls.append(ids.copy())

    # --- geometry helpers
    def _inside(self):
        seq = self.task_view["seq_index"].numpy()
        idx = np.arange(self.num_envs)
        c = self.corr[idx, seq]
        r = self.state.base_pos[:, :2].numpy()
        b = self.state.box_pos[:, :2].numpy()
        ri = np.array([points_inside(r[i], c[i]) for i in idx])
        bi = np.array([points_inside(b[i], c[i]) for i in idx])
        tol = self.cfg.corridor.goal_tolerance
        reached = np.linalg.norm(b - self.goals[idx, seq], axis=1) <= tol
        return ri, bi, reached

    def _write_inside(self):
        ri, bi, _ = self._inside()
        self.task_view["robot_inside"][:] = torch.as_tensor(ri, dtype=torch.float32)
        self.task_view["box_inside"][:] = torch.as_tensor(bi, dtype=torch.float32)

    def _reset_envs(self, mask):
        ids = np.nonzero(mask)[0]
        self.state.base_pos[ids, :2] = torch.as_tensor(self.spawn_robot[ids, :2],
                                                       dtype=torch.float32)
        self.state.box_pos[ids, :2] = torch.as_tensor(self.spawn_box[ids], dtype=torch.float32)
        self.task_view["seq_index"][ids] = 0
        self.step_count[ids] = 0

    def _obs(self):
        return Observation(actor=torch.zeros((self.num_envs, 690)),
                           critic=torch.zeros((self.num_envs, 138)))

    # --- VecEnv
    def reset(self):
        self._reset_envs(np.ones(self.num_envs, bool))
        self._write_inside()
        return self._obs()

    def step(self, actions):
        assert actions.shape == (self.num_envs, 12)
        n = self.num_envs
        self.step_count += 1
        fall, contact = np.zeros(n, bool), np.zeros(n)
        if self.script is not None:
            bxy, xxy, fall, contact = self.script(self, self.step_count.copy())
            self.state.base_pos[:, :2] = torch.as_tensor(bxy, dtype=torch.float32)
            self.state.box_pos[:, :2] = torch.as_tensor(xxy, dtype=torch.float32)
        ri, bi, reached = self._inside()
        cost = np.zeros((n, len(COST_NAMES)), np.float32)
        cost[:, 0], cost[:, 1] = ~ri * 1.0, ~bi * 2.0  # Table VII scales 1 and 2
        time_out = self.step_count >= self.cfg.max_episode_steps
        done = np.asarray(fall, bool) | time_out
        self._reset_envs(done)
        seq = self.task_view["seq_index"].numpy()
        adv = reached & ~done & (seq < self.task_view["seq_len"].numpy() - 1)
        self.task_view["seq_index"][torch.as_tensor(adv)] += 1
        self._write_inside()
        info = {"terms": {nm: torch.as_tensor(cost[:, k]) for k, nm in enumerate(COST_NAMES)},
                "fall": torch.as_tensor(np.asarray(fall, bool)),
                "obstacle_contact": torch.as_tensor(np.asarray(contact, np.float32))}
        return StepResult(obs=self._obs(), reward=torch.zeros(n), cost=torch.as_tensor(cost),
                          done=torch.as_tensor(done), time_out=torch.as_tensor(time_out),
                          info=info)


def factory(script=None, holder=None):
    """A ``sim_factory`` for harness.evaluate / missions.run_mission; ``holder`` (a list) receives
    the StubSim so a test can inspect it."""

    def make(cfg, num_envs, device, seed):
        sim = StubSim(cfg, num_envs, device, seed, script)
        if holder is not None:
            holder.append(sim)
        return sim

    return make
