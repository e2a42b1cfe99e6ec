"""Table XI evaluation: all (Size, Level) cells as ONE batch of envs through ``Sim.set_task``.

``evaluate(policy, cfg, sizes, levels, trials, device, seed)`` draws the trials
(:mod:`.protocol`), builds one Sim with one env per trial, hands every env its spawn, corridor
sequence and goal, rolls the policy out for the episode length while a
:class:`~.metrics.TrajectoryRecorder` copies what the metrics need, and scores the recorded arrays
with :func:`~.metrics.score` (the same code path the tests feed with hand-made trajectories).

A policy is any callable ``actor_obs (N, 690) -> actions (N, 12)`` on the Sim's device.
"""

from __future__ import annotations

import copy
import dataclasses
import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np
import torch

from ..config import SimConfig, load_configs, preset
from . import metrics, protocol

Policy = Callable[[torch.Tensor], torch.Tensor]
NUM_ACTIONS = 12


# ------------------------------------------------------------------------------- policies
def zero_policy(num_envs: int, device="cpu") -> Policy:
    """Always a = 0 (joint targets at the default pose); returns the same buffer every call."""
    buf = torch.zeros((int(num_envs), NUM_ACTIONS), device=device)
    return lambda obs: buf


def random_policy(num_envs: int, device="cpu", seed: int = 0, scale: float = 1.0) -> Policy:
    """a ~ U[-scale, scale] per joint per step, seeded; written in place into one buffer."""
    if not (0.0 < scale <= 10.0):
        raise ValueError(f"scale = {scale} is outside the allowed range (0, 10]")
    gen = torch.Generator(device=device).manual_seed(int(seed))
    buf = torch.zeros((int(num_envs), NUM_ACTIONS), device=device)

    def act(obs):
        torch.rand(buf.shape, generator=gen, device=buf.device, out=buf)
        return buf.mul_(2.0 * scale).sub_(scale)

    return act


def scripted_policy(num_envs: int, device="cpu", dt: float = 0.02, period_s: float = 0.5,
                    amplitude: float = 0.6) -> Policy:
    """Open-loop trot in place: thigh and calf offsets ``amplitude * sin(2 pi t / period)`` with
    diagonal pairs (FL, RR) and (FR, RL) in antiphase. A precomputed cycle is copied in place."""
    if not (0.0 < amplitude <= 2.0):
        raise ValueError(f"amplitude = {amplitude} is outside the allowed range (0, 2]")
    if not (2 * dt <= period_s <= 10.0):
        raise ValueError(f"period_s = {period_s} is outside the allowed range [2 dt, 10] s")
    steps = max(2, int(round(period_s / dt)))
    ph = 2 * math.pi * np.arange(steps) / steps
    cyc = np.zeros((steps, NUM_ACTIONS), np.float32)
    for leg, sgn in enumerate((1.0, -1.0, -1.0, 1.0)):  # FL, FR, RL, RR
        cyc[:, 3 * leg + 1] = sgn * amplitude * np.sin(ph)          # thigh
        cyc[:, 3 * leg + 2] = -sgn * amplitude * np.sin(ph)         # calf
    cycle = torch.as_tensor(cyc, device=device)
    buf = torch.zeros((int(num_envs), NUM_ACTIONS), device=device)
    k = [0]

    def act(obs):
        buf.copy_(cycle[k[0] % steps].expand_as(buf))
        k[0] += 1
        return buf

    return act


def _load_policy(path: Path, device):
    try:  # the learner's loader (learn/checkpoint.py; the runner may re-export it)
        from ..learn.checkpoint import load_policy
    except ImportError:  # pragma: no cover - older layout
        from ..learn.runner import load_policy
    return load_policy(path, device)


def _resolve(path: str | Path) -> Path:
    p = Path(path)
    p = p / "model_latest.pt" if p.is_dir() else p
    if not p.is_file():
        raise ValueError(f"checkpoint = {str(path)!r} does not exist (a model_*.pt file or a run "
                         "folder holding model_latest.pt)")
    return p


def checkpoint_policy(path: str | Path, device="cpu") -> Policy:
    """The deterministic actor (normaliser + mean action) of a training checkpoint file or run
    folder, as rebuilt by the learner's ``load_policy``; or an export (``corridorpush export``'s
    folder, policy.json, policy.pt2, policy.pt or policy.onnx), run as deployed
    (:func:`exported_policy`)."""
    from ..deploy.export import is_export

    if is_export(path):
        return exported_policy(path)
    pol = _load_policy(_resolve(path), device)

    def act(obs):
        with torch.no_grad():
            return pol(obs)

    act.dims = getattr(pol, "dims", None)
    return act


def exported_policy(path: str | Path) -> Policy:
    """An exported policy file run through its own runtime (``deploy.load_exported``: the .pt2
    or .pt named; ONNX Runtime for a .onnx path or a folder when onnxruntime is installed, else
    torch.export, else TorchScript), on the CPU whatever the Sim's device: each step copies the
    observations to the host and the actions back to the observations' device, one host sync a
    step. Evaluating the export beside its checkpoint shows that what ships acts like what
    trained."""
    from ..deploy.export import load_exported

    exp = load_exported(path)

    def act(obs):
        a = exp(obs.detach().to("cpu", torch.float32).numpy())
        return torch.as_tensor(a, device=obs.device)

    act.dims = dict(num_actor_obs=exp.contract.obs_dim, num_actions=exp.contract.action_dim)
    act.backend = exp.backend
    return act


def make_policy(kind: str, num_envs: int, device="cpu", seed: int = 0, dt: float = 0.02) -> Policy:
    """``zero`` | ``random`` | ``scripted`` (see the functions of the same names)."""
    if kind == "zero":
        return zero_policy(num_envs, device)
    if kind == "random":
        return random_policy(num_envs, device, seed)
    if kind == "scripted":
        return scripted_policy(num_envs, device, dt)
    raise ValueError(f"policy = {kind!r}; allowed: zero, random, scripted")


# ------------------------------------------------------------------------------- configs
def eval_config(base: str | SimConfig = "full", terrain: str = "mixed") -> SimConfig:
    """The evaluation config: a preset name or a config (e.g. a checkpoint's), with the given
    terrain and the external pushes / disturbance forces of Table VIII off (our reading: the
    paper's evaluation mentions none). Physical randomisation and observation noise stay."""
    cfg = preset(base) if isinstance(base, str) else copy.deepcopy(base)
    cfg.terrain = dataclasses.replace(cfg.terrain, kind=terrain)
    cfg.rand = dataclasses.replace(cfg.rand, push_velocity=(0.0, 0.0),
                                   disturbance_force=(0.0, 0.0))
    return cfg.validate()


def checkpoint_config(path: str | Path) -> SimConfig | None:
    """The SimConfig a checkpoint was trained with: its ``configs["sim"]`` entry, else the
    ``config.json`` of its run folder (an export: its contract's); None if neither has one."""
    from ..deploy.export import export_config, is_export

    if is_export(path):              # the training config travels in the contract
        return export_config(path)
    p = _resolve(path)
    try:
        from ..learn.checkpoint import read_checkpoint

        sim = (read_checkpoint(p).get("configs") or {}).get("sim")
        if sim is not None:
            return SimConfig.from_dict(sim)
    except ImportError:  # pragma: no cover
        pass
    f = p.parent / "config.json"
    return load_configs(f)[0] if f.is_file() else None


def checkpoint_eval_config(path: str | Path, base: str = "full",
                           terrain: str = "mixed") -> SimConfig:
    """Table XI's config for a checkpoint: :func:`eval_config` of the config it was trained with
    (``base``'s preset if it carries none), on ``terrain``."""
    return eval_config(checkpoint_config(path) or base, terrain)


# ------------------------------------------------------------------------------- rollout
def make_sim(cfg: SimConfig, num_envs: int, device, seed: int):
    """The real Sim (``corridorpush.sim.Sim``)."""
    from ..env import quiet_warp
    from ..sim import Sim  # imported when a real run needs it

    quiet_warp()
    return Sim(cfg, num_envs=num_envs, device=device, seed=seed)


def rollout(sim, policy: Policy, steps: int, detail_ids=None, progress=None,
            obs=None) -> metrics.Trajectories:
    """Run ``steps`` policy steps from ``obs`` (default: ``sim.reset()``) and return the
    recorded trajectories. The loop has no host synchronisation (the recorder copies on device)."""
    obs = sim.reset() if obs is None else obs
    rec = metrics.TrajectoryRecorder(sim.num_envs, steps, sim.dt, sim.device, detail_ids)
    rec.start(sim)
    for t in range(int(steps)):
        out = sim.step(policy(obs.actor))
        rec.record(t, sim, out)
        obs = out.obs
        if progress is not None and ((t + 1) % 50 == 0 or t + 1 == steps):
            progress(t + 1, steps)
    return rec.finish()


def check_spawn(sim, robot_xy, box_xy, tol: float = 0.05) -> None:
    """After the reset, robot and box must be where ``set_task`` put them (one host copy)."""
    b = sim.state.base_pos[:, :2].detach().cpu().numpy()
    x = sim.state.box_pos[:, :2].detach().cpu().numpy()
    err = max(np.abs(b - robot_xy).max(), np.abs(x - box_xy).max())
    if not err <= tol:
        raise RuntimeError(f"the Sim did not place robot/box at the set_task spawn (error "
                           f"{err:.3f} m > {tol} m); evaluation needs set_task spawns")


@dataclass
class EvalResults:
    trials: protocol.TrialSet
    outcomes: metrics.Outcomes
    cells: list
    """One dict per (size, level) cell: ``size``, ``level`` and :func:`metrics.summarize` keys."""
    trajectories: metrics.Trajectories
    meta: dict = field(default_factory=dict)


def check_episode_s(episode_s: float, policy_dt: float) -> float:
    """An evaluation horizon [s] as a float, or a ValueError naming ``episode_s`` and its range
    (one policy step to an hour)."""
    if not (policy_dt <= float(episode_s) <= 3600.0):
        raise ValueError(f"episode_s = {episode_s} is outside the allowed range "
                         f"[{policy_dt}, 3600] s")
    return float(episode_s)


def evaluate(policy: Policy, cfg: SimConfig | None = None, sizes=protocol.PAPER_SIZES,
             levels=(1, 2), trials: int = 216, device="cpu", seed: int = 0, *,
             arrival_tolerance: float = 0.25, episode_s: float | None = None,
             protocol_kw: dict | None = None, detail_ids=None, sim_factory=None,
             progress=None) -> EvalResults:
    """Table XI evaluation of ``policy`` on every (size, level) cell, ``trials`` trials each, as
    one batch. ``cfg`` defaults to :func:`eval_config` ("full", mixed terrain); its
    ``episode_length_s`` is the episode (20 s) unless ``episode_s`` is given. ``protocol_kw``
    goes to :func:`protocol.make_trials` (``box_half`` defaults to half the largest box edge of
    ``cfg.rand.box_size``). ``detail_ids``: envs whose full state is recorded (USD).
    ``sim_factory(cfg, num_envs, device, seed)`` replaces the Sim (tests). Seeded: the trials
    and the Sim come from ``seed``."""
    metrics.check_arrival_tolerance(arrival_tolerance)    # before the rollout, not after it
    cfg = copy.deepcopy(cfg) if cfg is not None else eval_config()
    episode_s = check_episode_s(cfg.episode_length_s if episode_s is None else episode_s,
                                cfg.policy_dt)
    # Level-2 local goals are pulled inside C0 by the largest box half-edge of the config; a box
    # that starts within the Sim's local-goal tolerance of g0 switches at once (protocol doc)
    pkw = {"box_half": 0.5 * float(cfg.rand.box_size[1]),
           "switch_tolerance": float(cfg.corridor.goal_tolerance), **(protocol_kw or {})}
    ts = protocol.make_trials(sizes, levels, trials, seed, **pkw)
    n = len(ts)
    steps = int(round(episode_s / cfg.policy_dt))
    cfg.num_envs = n
    cfg.obstacles = ()
    cfg.max_corridors = max(int(cfg.max_corridors), int(ts.seq_len.max()))
    # The Sim's own time limit is set past the recorded horizon: every recorded step is then a
    # real state of the trial's only episode (a done step can only be a termination).
    cfg.episode_length_s = episode_s + 10 * cfg.policy_dt
    cfg.validate()
    sim = (sim_factory or make_sim)(cfg, n, device, seed)
    for ids, cors, lgs in protocol.task_groups(ts):
        sim.set_task(ids, cors, ts.goal[ids], local_goals=lgs, robot_pose=ts.robot_pose[ids],
                     box_pos=ts.box_pos[ids])
    t0 = time.perf_counter()
    obs = sim.reset()
    check_spawn(sim, ts.robot_pose[:, :2], ts.box_pos)
    traj = rollout(sim, policy, steps, detail_ids, progress, obs=obs)
    wall = time.perf_counter() - t0
    out = metrics.score(traj, ts.goal, arrival_tolerance)
    cells = []
    for c, (size, level) in enumerate(ts.cells):
        cells.append({"size": size, "level": level, **metrics.summarize(out, ts.cell == c)})
    meta = {"seed": int(seed), "trials_per_cell": int(trials), "num_envs": n, "steps": steps,
            "episode_s": episode_s, "policy_dt": cfg.policy_dt,
            "arrival_tolerance": float(arrival_tolerance),
            "local_goal_tolerance": float(cfg.corridor.goal_tolerance),
            "terrain": cfg.terrain.kind, "box_size_range": list(cfg.rand.box_size),
            "device": str(device), "rollout_wall_s": wall,
            "protocol": pkw, "sim_config": cfg.to_dict()}
    return EvalResults(trials=ts, outcomes=out, cells=cells, trajectories=traj, meta=meta)
