"""Trajectory recording and scoring: the single code path of the real runs and of the tests.

:class:`TrajectoryRecorder` copies, after every ``Sim.step``, the quantities the metrics need into
buffers preallocated on the Sim's device (``Tensor.copy_`` into a slice: no allocation, no host
synchronisation, so a CUDA run is not slowed by the recording); :meth:`~TrajectoryRecorder.finish`
makes one host copy, a :class:`Trajectories` of NumPy arrays, which :func:`score` turns into
per-trial outcomes.

Recorded step ``t`` (0-based) is the state after ``t + 1`` policy steps, at time ``(t + 1) dt``.

Scoring rules (docs/evaluation.md, "Metrics"):

* A trial ends at its first ``done`` step (fall, base contact, divergence or time-out) or at the
  last recorded step. On a done step the Sim has already reset the env, so the state views show the new
  episode: positions are not used there, and inside/outside comes from that step's corridor costs
  (``c_safe_corridor``, ``c_box_safe_corridor`` > 0 means outside), which were computed before the
  reset.
* Inside at step t: robot base and box centre both inside the active corridor, read from the
  Sim's ``robot_inside`` / ``box_inside`` after the step (computed for the corridor that is active
  after the step, so at a corridor switch the next corridor counts).
* Arrival: box centre within ``arrival_tolerance`` of the final goal at a non-done step; first
  arrival time = ``(t + 1) dt`` of the first such step.
* Success: arrival and inside at every step of the trial.
* Violation time: ``dt`` x steps not inside. Falls: any ``info["fall"]`` in the trial. Obstacle
  contact steps: steps with ``info["obstacle_contact"] > 0``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import torch

DETAIL_FIELDS = ("base_pos", "base_quat", "box_pos", "box_quat", "joint_pos")
"""State fields kept for the envs of ``detail_ids`` (plots of 3D paths, USD)."""
_FLOAT_FLAGS = ("robot_inside", "box_inside", "obstacle_contact", "robot_cost_out",
                "box_cost_out")


@dataclass
class Trajectories:
    """Host copies of one rollout: T recorded steps, N envs (positions env-local [m])."""

    dt: float
    """Policy step [s]."""
    base_xy: np.ndarray
    """(T, N, 2) robot base position after each step [m]."""
    box_xy: np.ndarray
    """(T, N, 2) box centre [m]."""
    robot_inside: np.ndarray
    """(T, N) bool: robot base inside the active corridor."""
    box_inside: np.ndarray
    """(T, N) bool."""
    seq_index: np.ndarray
    """(T, N) int: active corridor of the sequence."""
    fall: np.ndarray
    """(T, N) bool: ``info["fall"]``."""
    done: np.ndarray
    """(T, N) bool."""
    obstacle_contact: np.ndarray
    """(T, N) bool: robot or box touched an obstacle this step."""
    robot_cost_out: np.ndarray
    """(T, N) bool: ``c_safe_corridor > 0`` this step (pre-reset geometry)."""
    box_cost_out: np.ndarray
    """(T, N) bool: ``c_box_safe_corridor > 0`` this step."""
    base_xy0: np.ndarray
    """(N, 2) robot base after the reset, before the first step [m]."""
    box_xy0: np.ndarray
    """(N, 2) box centre after the reset [m]."""
    box_size0: np.ndarray | None = None
    """(N, 3) box edge lengths of the episode [m] (None where the Sim has no ``box_size``)."""
    detail_ids: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    """(n,) env ids whose full state is in ``detail``."""
    detail: dict = field(default_factory=dict)
    """{name: (T + 1, n, ...)} for DETAIL_FIELDS; index 0 is the state after the reset."""

    @property
    def steps(self) -> int:
        return self.base_xy.shape[0]

    @property
    def num_envs(self) -> int:
        return self.base_xy.shape[1]


class TrajectoryRecorder:
    """Preallocated device buffers for ``steps`` policy steps of ``num_envs`` envs.

    Usage: ``rec.start(sim)`` after the reset, ``rec.record(t, sim, out)`` after step t,
    ``rec.finish()``. ``sim`` needs ``state`` (torch views ``base_pos``, ``box_pos``, ...) and
    ``task_view`` (``robot_inside``, ``box_inside``, ``seq_index``); ``out`` is a StepResult.
    """

    def __init__(self, num_envs: int, steps: int, dt: float, device="cpu", detail_ids=None):
        if not (1 <= int(steps) <= 10_000_000):
            raise ValueError(f"steps = {steps} is outside the allowed range [1, 10000000]")
        if not (dt > 0):
            raise ValueError(f"dt = {dt} must be > 0 [s]")
        n, t = int(num_envs), int(steps)
        self.dt, self.steps, self.num_envs = float(dt), t, n
        dev = torch.device(device)
        z = dict(device=dev)
        # copy_ converts dtypes in place; float flags are thresholded once, in finish()
        self._b = {
            "base_xy": torch.zeros((t, n, 2), dtype=torch.float32, **z),
            "box_xy": torch.zeros((t, n, 2), dtype=torch.float32, **z),
            "seq_index": torch.zeros((t, n), dtype=torch.int32, **z),
            **{k: torch.zeros((t, n), dtype=torch.float32, **z) for k in _FLOAT_FLAGS},
            **{k: torch.zeros((t, n), dtype=torch.bool, **z) for k in ("fall", "done")},
        }
        self._xy0 = {"base_xy0": torch.zeros((n, 2), **z), "box_xy0": torch.zeros((n, 2), **z)}
        self._box_size = None
        ids = np.zeros(0, dtype=np.int64) if detail_ids is None else np.asarray(detail_ids)
        if ids.size and (ids.min() < 0 or ids.max() >= n):
            raise ValueError(f"detail_ids must be env ids in [0, {n - 1}], got {ids.tolist()}")
        self.detail_ids = ids.astype(np.int64)
        self._ids_t = torch.as_tensor(self.detail_ids, device=dev)
        self._detail = {}
        self._count = 0

    def _copy_detail(self, row: int, state):
        if not self.detail_ids.size:
            return
        for k in DETAIL_FIELDS:
            src = getattr(state, k)
            if k not in self._detail:
                self._detail[k] = torch.zeros((self.steps + 1, len(self.detail_ids),
                                               *src.shape[1:]), dtype=torch.float32,
                                              device=src.device)
            # index_select writes into a slice of the preallocated buffer
            torch.index_select(src, 0, self._ids_t, out=self._detail[k][row])

    def start(self, sim) -> None:
        """Snapshot of the state after the reset (path starts, detail row 0)."""
        self._xy0["base_xy0"].copy_(sim.state.base_pos[:, :2])
        self._xy0["box_xy0"].copy_(sim.state.box_pos[:, :2])
        if hasattr(sim.state, "box_size"):
            self._box_size = sim.state.box_size.detach().clone()
        self._copy_detail(0, sim.state)

    def record(self, t: int, sim, out) -> None:
        """Copy step ``t``'s quantities (device to device; no host sync)."""
        b, tv, info = self._b, sim.task_view, out.info
        b["base_xy"][t].copy_(sim.state.base_pos[:, :2])
        b["box_xy"][t].copy_(sim.state.box_pos[:, :2])
        b["robot_inside"][t].copy_(tv["robot_inside"])
        b["box_inside"][t].copy_(tv["box_inside"])
        b["seq_index"][t].copy_(tv["seq_index"])
        b["done"][t].copy_(out.done)
        if "fall" in info:
            b["fall"][t].copy_(info["fall"])
        if "obstacle_contact" in info:
            b["obstacle_contact"][t].copy_(info["obstacle_contact"])
        terms = info.get("terms", {})
        if "safe_corridor" in terms:
            b["robot_cost_out"][t].copy_(terms["safe_corridor"])
        if "box_safe_corridor" in terms:
            b["box_cost_out"][t].copy_(terms["box_safe_corridor"])
        self._copy_detail(t + 1, sim.state)
        self._count = max(self._count, t + 1)

    def finish(self) -> Trajectories:
        """Host copies of the ``record``-ed steps (one synchronisation, after the rollout)."""
        t = self._count
        h = {k: v[:t].cpu().numpy() for k, v in self._b.items()}
        for k in _FLOAT_FLAGS:  # inside flags are 0/1 floats; costs and contacts count when > 0
            h[k] = h[k] > (0.5 if k in ("robot_inside", "box_inside") else 0.0)
        return Trajectories(dt=self.dt, **h,
                            **{k: v.cpu().numpy().astype(np.float64) for k, v in self._xy0.items()},
                            box_size0=None if self._box_size is None else
                            self._box_size.cpu().numpy().astype(np.float64),
                            detail_ids=self.detail_ids,
                            detail={k: v[:t + 1].cpu().numpy() for k, v in self._detail.items()})


@dataclass
class Outcomes:
    """Per-trial results of :func:`score` (N trials)."""

    arrived: np.ndarray
    """(N,) bool."""
    first_arrival_time: np.ndarray
    """(N,) first arrival time [s]; NaN where not arrived."""
    success: np.ndarray
    """(N,) bool: arrived and inside at every step of the trial."""
    violation_steps: np.ndarray
    """(N,) int: steps with robot or box outside the active corridor."""
    violation_time: np.ndarray
    """(N,) violation_steps * dt [s]."""
    fell: np.ndarray
    """(N,) bool."""
    obstacle_contact_steps: np.ndarray
    """(N,) int."""
    trial_steps: np.ndarray
    """(N,) int: steps of the trial (up to and including its done step)."""
    final_dist: np.ndarray
    """(N,) box-to-final-goal distance at the last non-done step (inf if none) [m]."""
    max_seq_index: np.ndarray
    """(N,) int: the furthest corridor of the sequence reached (-1 if no non-done step)."""

    def row(self, i: int) -> dict:
        """Trial ``i`` as JSON-ready Python values."""
        out = {}
        for k, v in self.__dict__.items():
            x = v[i].item()
            out[k] = None if isinstance(x, float) and not np.isfinite(x) else x
        return out


def check_arrival_tolerance(arrival_tolerance: float) -> float:
    """``arrival_tolerance`` [m] as a float, or a ValueError naming it and its range (the
    harness checks it before a rollout, not after)."""
    if not (0.0 < float(arrival_tolerance) <= 5.0):
        raise ValueError(f"arrival_tolerance = {arrival_tolerance} is outside the allowed range "
                         "(0, 5] m")
    return float(arrival_tolerance)


def step_masks(traj: Trajectories) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(in_trial, state_ok, outside)``, each (T, N) bool: the steps of each trial (up to its
    first done step), the steps whose state views are the trial's (before that step), and the
    trial's steps outside the active corridor (rules in the module docstring)."""
    done = np.asarray(traj.done, dtype=bool)
    T = done.shape[0]
    t_idx = np.arange(T)[:, None]                                    # (T, 1)
    first_done = np.where(done.any(axis=0), done.argmax(axis=0), T)  # (N,) T where never done
    in_trial = t_idx <= np.minimum(first_done, T - 1)[None, :]       # steps of the trial
    state_ok = t_idx < first_done[None, :]                           # state views are valid
    inside_view = traj.robot_inside & traj.box_inside
    inside_cost = ~traj.robot_cost_out & ~traj.box_cost_out
    inside = np.where(state_ok, inside_view, inside_cost)
    return in_trial, state_ok, in_trial & ~inside


def score(traj: Trajectories, final_goal, arrival_tolerance: float = 0.25) -> Outcomes:
    """Per-trial outcomes from recorded arrays (rules in the module docstring).
    ``final_goal`` (N, 2) [m]; ``arrival_tolerance`` [m]."""
    arrival_tolerance = check_arrival_tolerance(arrival_tolerance)
    goal = np.asarray(final_goal, dtype=np.float64)
    T, N = traj.steps, traj.num_envs
    if goal.shape != (N, 2):
        raise ValueError(f"final_goal must have shape ({N}, 2), got {goal.shape}")
    in_trial, state_ok, outside = step_masks(traj)

    dist = np.linalg.norm(traj.box_xy.astype(np.float64) - goal[None], axis=-1)   # (T, N)
    at_goal = state_ok & (dist <= arrival_tolerance)
    arrived = at_goal.any(axis=0)
    first = np.where(arrived, at_goal.argmax(axis=0), -1)
    t_arr = np.where(arrived, (first + 1) * traj.dt, np.nan)

    viol = outside.sum(axis=0)

    last_ok = state_ok.sum(axis=0) - 1                               # last valid state step
    has_ok = last_ok >= 0
    final_dist = np.where(has_ok, dist[np.maximum(last_ok, 0), np.arange(N)], np.inf)
    seq = np.where(state_ok, traj.seq_index, -1).max(axis=0)
    return Outcomes(
        arrived=arrived, first_arrival_time=t_arr, success=arrived & (viol == 0),
        violation_steps=viol.astype(np.int64), violation_time=viol * traj.dt,
        fell=(traj.fall & in_trial).any(axis=0),
        obstacle_contact_steps=(traj.obstacle_contact & in_trial).sum(axis=0).astype(np.int64),
        trial_steps=in_trial.sum(axis=0).astype(np.int64), final_dist=final_dist,
        max_seq_index=seq.astype(np.int64))


def summarize(outcomes: Outcomes, mask=None) -> dict:
    """Aggregate metrics over the trials selected by ``mask`` (default all):
    ``n``, ``arrival_rate`` [%], ``success_rate`` [%], ``time_mean`` (first arrival, mean over
    arrived trials; None if none) [s], ``violation_time_mean`` [s], ``falls`` (count),
    ``fall_rate`` [%], ``obstacle_contact_rate`` [%] (trials with any contact)."""
    m = np.ones(len(outcomes.arrived), bool) if mask is None else np.asarray(mask, bool)
    n = int(m.sum())
    if n == 0:
        raise ValueError("summarize: the mask selects no trial")
    arr = outcomes.arrived[m]
    times = outcomes.first_arrival_time[m][arr]
    pct = lambda x: 100.0 * float(np.mean(x))  # noqa: E731
    return {
        "n": n,
        "arrival_rate": pct(arr),
        "success_rate": pct(outcomes.success[m]),
        "time_mean": float(times.mean()) if times.size else None,
        "violation_time_mean": float(outcomes.violation_time[m].mean()),
        "falls": int(outcomes.fell[m].sum()),
        "fall_rate": pct(outcomes.fell[m]),
        "obstacle_contact_rate": pct(outcomes.obstacle_contact_steps[m] > 0),
    }
