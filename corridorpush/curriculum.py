"""Corridor curriculum (section III-B): zeta and the margin range from the achieved share of r_1.

The rule (docs/task.md), applied once per learner iteration ("per batch") by :meth:`update`:

* ``share`` = mean over the episodes that finished in the batch of
  ``(sum over the episode of the r_1 term) / (episode steps)``; r_1 = exp(-|p_goal - p_obj|) lies in
  [0, 1], so the share does too. A batch with no finished episode leaves everything unchanged.
* momentum: ``s <- mu s + (1 - mu) share`` (``mu = CorridorConfig.curriculum_momentum``; the first
  share initialises ``s``).
* target level = number of ``level_thresholds`` that ``s`` reaches (``s >= t``): with the defaults
  level 0 (zeta 0.4, margin U[0.4, 0.6]) below 20 %, level 1 (0.25, U[0.3, 0.6]) for 20-30 %,
  level 2 (0, U[0.2, 0.6]) from 30 %.
* annealing: the level only moves up (``level = max(level, target)``), so zeta is annealed
  downward as training progresses and never oscillates back.
* ``CorridorConfig.curriculum = False``: the last level (the training distribution the curriculum
  anneals to), fixed.

The level is written into the task layer's device scalars ``zeta`` (1,) and ``margin_range`` (2,),
so a captured step sees the change without re-capture. Host side only (outside the step).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import torch
import warp as wp

from .config import CorridorConfig


class Curriculum:
    """Per-batch corridor curriculum writing ``zeta`` and ``margin_range`` device scalars.

    Args:
        cfg: the corridor section (levels, thresholds, momentum, on/off).
        zeta: (1,) float32 Warp array, ``TaskArrays.zeta``.
        margin_range: (2,) float32 Warp array, ``TaskArrays.margin_range`` [m].
    """

    def __init__(self, cfg: CorridorConfig, zeta: wp.array, margin_range: wp.array):
        cfg.validate()
        if zeta.shape != (1,) or margin_range.shape != (2,):
            raise ValueError(f"Curriculum needs zeta of shape (1,) and margin_range of shape (2,), "
                             f"got {zeta.shape} and {margin_range.shape}")
        self.cfg = cfg
        self._zeta = zeta
        self._margin = margin_range
        self.num_levels = len(cfg.zeta_levels)
        self.level = 0 if cfg.curriculum else self.num_levels - 1
        self.share_ema: float | None = None
        self.updates = 0
        # device-side accumulators of record(): sum of per-episode shares, number of episodes
        self._acc_share: torch.Tensor | None = None
        self._acc_count: torch.Tensor | None = None
        self._write()

    # ---------------------------------------------------------------------------- values
    @property
    def zeta(self) -> float:
        """zeta of the current level (alpha ~ U[0.5 - zeta, 1])."""
        return float(self.cfg.zeta_levels[self.level])

    @property
    def margin(self) -> tuple[float, float]:
        """Margin range (m_min, m_max) [m] of the current level."""
        lo, hi = self.cfg.margin_levels[self.level]
        return float(lo), float(hi)

    def target_level(self, share: float) -> int:
        """Level whose share band holds ``share``: the number of thresholds t with share >= t."""
        return sum(1 for t in self.cfg.level_thresholds if share >= t)

    # ---------------------------------------------------------------------------- update
    def update(self, share: float | None) -> int:
        """One batch: fold ``share`` (in [0, 1]; None or NaN = no finished episode) into the
        momentum average and raise the level if the average reached the next band. Returns the
        level."""
        if share is None:
            return self.level
        share = float(share)
        if math.isnan(share):
            return self.level
        if not 0.0 <= share <= 1.0:
            raise ValueError(f"Curriculum.update: share = {share} is outside the allowed range "
                             "[0, 1] (mean of episode r_1 sum / episode steps)")
        mu = float(self.cfg.curriculum_momentum)
        # s <- mu s + (1 - mu) share, initialised by the first share
        self.share_ema = share if self.share_ema is None else mu * self.share_ema + (1 - mu) * share
        self.updates += 1
        if self.cfg.curriculum:
            new = max(self.level, self.target_level(self.share_ema))
            if new != self.level:
                self.level = new
                self._write()
        return self.level

    def record(self, r1_sum: torch.Tensor, steps: torch.Tensor, done: torch.Tensor) -> None:
        """Accumulate, on device and without host sync, the episode shares r1_sum / steps of the
        envs with ``done`` (all (N,) tensors: the episode sum of the r_1 term, the episode's steps,
        episode ended). :meth:`step` turns them into one :meth:`update`."""
        d = done.to(torch.float32)
        share = r1_sum.to(torch.float32) / steps.to(torch.float32).clamp(min=1.0)
        s, c = (share * d).sum(), d.sum()
        if self._acc_share is None:
            self._acc_share, self._acc_count = s, c
        else:
            self._acc_share = self._acc_share + s
            self._acc_count = self._acc_count + c

    def step(self) -> int:
        """End of a batch: update with the mean of the recorded shares (none: no change) and clear
        the accumulators. Synchronises with the device once."""
        share = None
        if self._acc_count is not None:
            count = float(self._acc_count.item())
            if count > 0:
                share = min(1.0, max(0.0, float(self._acc_share.item()) / count))
        self._acc_share = self._acc_count = None
        return self.update(share)

    def set_level(self, level: int) -> None:
        """Force a level (evaluation, fine-tuning)."""
        if not 0 <= int(level) < self.num_levels:
            raise ValueError(f"Curriculum.set_level: level = {level} is outside the allowed range "
                             f"[0, {self.num_levels - 1}]")
        self.level = int(level)
        self._write()

    # ---------------------------------------------------------------------------- state
    def state_dict(self) -> dict[str, Any]:
        return {"level": self.level, "share_ema": self.share_ema, "updates": self.updates}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.set_level(int(state["level"]))
        ema = state.get("share_ema")
        self.share_ema = None if ema is None else float(ema)
        self.updates = int(state.get("updates", 0))

    def _write(self) -> None:
        self._zeta.assign(np.array([self.zeta], dtype=np.float32))
        self._margin.assign(np.array(self.margin, dtype=np.float32))
