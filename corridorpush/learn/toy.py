"""A small constrained task for the learner: a point mass that must reach a goal in a corridor.

Batched in torch (any device), it implements :class:`corridorpush.env.VecEnv`. Everything is in
the corridor frame: the corridor is the rectangle ``|x| <= L, |y| <= W`` with ``W`` drawn per
episode. The goal is drawn so that it often lies *outside* the corridor (beyond a side edge,
like the paper's Level-2 goals): the return alone pulls the point out, the corridor cost keeps it
in. Unconstrained, the best policy sits on the goal; constrained, on the edge point nearest it.

Per step (dt [s], actions u clipped to [-1, 1]^2)::

    p      <- p + v_max * dt * clip(u)                 # velocity command [m]
    r      = exp(-|p - g|)                             # "reach" reward, in (0, 1]
    c_0    = 1[p outside the corridor]                 # "corridor" cost (binary)
    c_1    = max(0, |clip(u)| - u_lim)                 # "speed" cost (magnitude)
    terminated = |x| > L + arena_margin or |y| > W + arena_margin
    time_out   = episode step >= episode_length_s / dt

Actor observation (9): ``p, g - p, W, edge distances (x - L, -x - L, y - W, -y - W)`` [m];
critic observation (11): the same plus the remaining episode fraction and 1[g inside].
``state_dict`` holds the *whole* state (positions, goals, widths, step counters, episode sums,
RNG), so a resumed run continues exactly.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import torch

from ..env import Observation, StepResult

TOY_COST_NAMES = ("corridor", "speed")
TOY_CAT_P_MAX = (0.25, 0.1)
"""CaT p_max per toy cost (corridor, speed), like the paper's corridor / motor-limit values."""


@dataclass
class ToyConfig:
    """Point-mass corridor task."""

    num_envs: int = 256
    dt: float = 0.1
    """Policy step [s]."""
    episode_length_s: float = 5.0
    max_speed: float = 1.0
    """Speed per action unit [m/s]."""
    half_length: float = 2.0
    """Corridor half-length L [m]."""
    half_width: tuple[float, float] = (0.4, 0.8)
    """Range of the corridor half-width W [m]."""
    goal_out: float = 0.5
    """Goals are drawn with |y_g| up to W + goal_out [m]: some lie outside the corridor."""
    speed_limit: float = 1.0
    """|clip(u)| above this costs (|u| <= sqrt(2))."""
    arena_margin: float = 1.5
    """Terminate this far outside the corridor [m]."""

    def validate(self) -> "ToyConfig":
        for name, lo, hi in (("dt", 1e-3, 1.0), ("episode_length_s", 0.1, 1e4),
                             ("max_speed", 1e-3, 100.0), ("half_length", 0.1, 100.0),
                             ("goal_out", 0.0, 100.0), ("speed_limit", 0.0, 2.0),
                             ("arena_margin", 0.01, 100.0)):
            v = float(getattr(self, name))
            if not (math.isfinite(v) and lo <= v <= hi):
                raise ValueError(f"toy.{name} = {v} is outside the allowed range [{lo}, {hi}]")
        if not 1 <= int(self.num_envs) <= 1 << 20:
            raise ValueError(f"toy.num_envs = {self.num_envs}; allowed range [1, 1048576]")
        w0, w1 = self.half_width
        if not 0.05 <= w0 <= w1 <= 100.0:
            raise ValueError(f"toy.half_width = {self.half_width}; needs 0.05 <= min <= max "
                             "<= 100")
        return self

    def to_dict(self) -> dict:
        return asdict(self)


class PointMassCorridor:
    """The toy VecEnv. Returned tensors are buffers reused from step to step (like the Sim)."""

    num_actor_obs = 9
    num_critic_obs = 11
    num_actions = 2
    cost_names = TOY_COST_NAMES
    cost_thresholds = (0.0, 0.0)

    def __init__(self, cfg: ToyConfig | None = None, num_envs: int | None = None,
                 device: str | torch.device = "cpu", seed: int = 0):
        cfg = cfg or ToyConfig()
        if num_envs is not None:
            cfg = ToyConfig(**{**asdict(cfg), "num_envs": int(num_envs)})
        self.cfg = cfg.validate()
        self.num_envs = n = int(cfg.num_envs)
        self.device = torch.device(device)
        self.max_episode_length = int(round(cfg.episode_length_s / cfg.dt))
        self.gen = torch.Generator(device=self.device)
        self.gen.manual_seed(int(seed))
        z = lambda *s: torch.zeros(n, *s, device=self.device)
        self.pos, self.goal, self.width = z(2), z(2), z()
        self.step_count = torch.zeros(n, dtype=torch.long, device=self.device)
        self.ep_sums = z(3)                   # reach, corridor, speed
        self._actor, self._critic = z(self.num_actor_obs), z(self.num_critic_obs)
        self._reward, self._cost = z(), z(2)
        self._done = torch.zeros(n, dtype=torch.bool, device=self.device)
        self._time_out = torch.zeros_like(self._done)
        self.reset()

    # ------------------------------------------------------------------ sampling
    def _sample(self):
        """A fresh episode for every env: (pos (N, 2), goal (N, 2), width (N,))."""
        c, n = self.cfg, self.num_envs
        u = lambda *s: torch.rand(*s, generator=self.gen, device=self.device)
        w = c.half_width[0] + (c.half_width[1] - c.half_width[0]) * u(n)
        el = 0.8 * c.half_length
        pos = torch.stack([el * (2 * u(n) - 1), 0.8 * w * (2 * u(n) - 1)], -1)
        goal = torch.stack([el * (2 * u(n) - 1), (w + c.goal_out) * (2 * u(n) - 1)], -1)
        return pos, goal, w

    def _reset_where(self, mask: torch.Tensor) -> None:
        pos, goal, w = self._sample()
        m = mask.unsqueeze(-1)
        self.pos.copy_(torch.where(m, pos, self.pos))
        self.goal.copy_(torch.where(m, goal, self.goal))
        self.width.copy_(torch.where(mask, w, self.width))
        self.step_count.masked_fill_(mask, 0)
        self.ep_sums.masked_fill_(m, 0.0)

    def _edge_dist(self) -> torch.Tensor:
        """(N, 4) signed distances to the edges x = L, x = -L, y = W, y = -W (> 0 outside)."""
        x, y, L, w = self.pos[:, 0], self.pos[:, 1], self.cfg.half_length, self.width
        return torch.stack([x - L, -x - L, y - w, -y - w], -1)

    def _write_obs(self) -> Observation:
        d = self._edge_dist()
        self._actor.copy_(torch.cat([self.pos, self.goal - self.pos, self.width[:, None], d], -1))
        remaining = 1.0 - self.step_count.float() / self.max_episode_length
        g_in = ((self.goal[:, 0].abs() <= self.cfg.half_length)
                & (self.goal[:, 1].abs() <= self.width)).float()
        self._critic.copy_(torch.cat([self._actor, remaining[:, None], g_in[:, None]], -1))
        return Observation(actor=self._actor, critic=self._critic)

    # ------------------------------------------------------------------ VecEnv
    def reset(self) -> Observation:
        """Fresh episodes everywhere, with random elapsed steps so that time-outs are spread
        over the episode length instead of coming all at once."""
        self._reset_where(torch.ones(self.num_envs, dtype=torch.bool, device=self.device))
        self.step_count.copy_(torch.randint(0, self.max_episode_length, (self.num_envs,),
                                            generator=self.gen, device=self.device))
        return self._write_obs()

    def step(self, actions: torch.Tensor) -> StepResult:
        c = self.cfg
        u = actions.clamp(-1.0, 1.0)
        self.pos += c.max_speed * c.dt * u
        self.step_count += 1
        reward = torch.exp(-(self.pos - self.goal).norm(dim=-1))
        outside = (self._edge_dist().max(-1).values > 0.0).float()
        speed = (u.norm(dim=-1) - c.speed_limit).clamp(min=0.0)
        terms = torch.stack([reward, outside, speed], -1)
        self.ep_sums += terms
        x, y = self.pos[:, 0].abs(), self.pos[:, 1].abs()
        terminated = (x > c.half_length + c.arena_margin) | (y > self.width + c.arena_margin)
        time_out = self.step_count >= self.max_episode_length
        done = terminated | time_out
        n_done = done.float().sum().clamp(min=1.0)
        ep_mean = (self.ep_sums * done.float().unsqueeze(-1)).sum(0) / n_done
        info = {"episode": {"reach": ep_mean[0], "corridor": ep_mean[1], "speed": ep_mean[2]},
                "terms": {"reach": reward, "corridor": outside, "speed": speed}}
        self._reward.copy_(reward)
        self._cost.copy_(torch.stack([outside, speed], -1))
        self._done.copy_(done)
        self._time_out.copy_(time_out & ~terminated)
        self._reset_where(done)
        return StepResult(self._write_obs(), self._reward, self._cost, self._done,
                          self._time_out, info)

    def state_dict(self) -> dict:
        return {"pos": self.pos.clone(), "goal": self.goal.clone(), "width": self.width.clone(),
                "step_count": self.step_count.clone(), "ep_sums": self.ep_sums.clone(),
                "rng": self.gen.get_state(), "cfg": self.cfg.to_dict()}

    def load_state_dict(self, state: dict) -> None:
        if state["pos"].shape != self.pos.shape:
            raise ValueError(f"toy state for {state['pos'].shape[0]} envs, this env has "
                             f"{self.num_envs}")
        for k in ("pos", "goal", "width", "step_count", "ep_sums"):
            getattr(self, k).copy_(state[k])
        self.gen.set_state(state["rng"].cpu())
        self._write_obs()
