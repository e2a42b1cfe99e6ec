"""Missions: a scene file (JSON) with obstacles, spawn, box and goal, planned into a corridor
sequence and run through the Sim (the paper's "custom environments", Fig. 2).

File format (``corridorpush-mission/1``; lengths [m], angles [rad], env-local frame)::

    {
      "format": "corridorpush-mission/1",
      "name": "corner",                          # required, [A-Za-z0-9_-]+
      "description": "free text",                # optional
      "bounds": [xmin, xmax, ymin, ymax],        # planning area (corridors stay inside)
      "terrain": "flat",                         # optional: flat | rough | slope | mixed
      "episode_s": 40.0,                         # optional, default 40
      "robot": {"pos": [x, y], "yaw": 0.0},
      "box": {"pos": [x, y], "size": 0.6, "mass": 6.0},   # cube edge, mass [kg]
      "goal": [x, y],
      "obstacles": [{"center": [x, y], "size": [sx, sy], "height": 0.5, "yaw": 0.0}, ...],
      "planner": {"clearance": 0.25, ...},       # optional PlannerConfig fields
      "corridors": [{"vertices": [[x, y] x 4], "local_goal": [x, y]}, ...]   # optional
    }

Obstacles become static box colliders of every world (``SimConfig.obstacles``, full edge lengths,
resting on the ground). Without ``corridors`` the planner (:mod:`.planner`) makes them; given
corridors are checked by the same rules (CCW, obstacle-free for the footprint, connected).
"""

from __future__ import annotations

import copy
import dataclasses
import json
import re
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path

import numpy as np

from ..config import SimConfig, check_int, preset
from . import harness, metrics
from .planner import Plan, PlannerConfig, check_corridors, footprint_radius, plan_corridors

FORMAT = "corridorpush-mission/1"
_KEYS = {"format", "name", "description", "bounds", "terrain", "episode_s", "robot", "box",
         "goal", "obstacles", "planner", "corridors"}


@dataclass
class Mission:
    name: str
    bounds: tuple[float, float, float, float]
    robot_pose: np.ndarray
    """(3,) x, y [m], yaw [rad]."""
    box_pos: np.ndarray
    """(2,) [m]."""
    box_size: float
    box_mass: float
    goal: np.ndarray
    """(2,) [m]."""
    obstacles: np.ndarray
    """(K, 6) rows (cx, cy, size_x, size_y, height, yaw), as SimConfig.obstacles."""
    episode_s: float = 40.0
    terrain: str = "flat"
    description: str = ""
    planner: PlannerConfig = field(default_factory=PlannerConfig)
    corridors: np.ndarray | None = None
    """(K, 4, 2) hand-given corridors, or None to plan."""
    local_goals: np.ndarray | None = None

    def plan(self) -> Plan:
        """The corridor chain: the file's corridors (checked) or the planner's."""
        rho = footprint_radius(self.planner.robot_radius, self.box_size)
        if self.corridors is None:
            return plan_corridors(self.obstacles, self.robot_pose[:2], self.box_pos, self.goal,
                                  self.box_size, self.bounds, self.planner)
        problems = check_corridors(self.corridors, self.local_goals, self.obstacles,
                                   self.robot_pose[:2], self.box_pos, self.goal, rho)
        if problems:
            raise ValueError(f"mission {self.name!r}: corridors: " + "; ".join(problems))
        return Plan(corridors=self.corridors, local_goals=self.local_goals,
                    waypoints=np.concatenate([self.box_pos[None], self.local_goals]),
                    footprint_radius=rho)


def _vec(d, key, n, where):
    if key not in d:
        raise ValueError(f"mission: {where}{key} is missing")
    v = np.asarray(d[key], dtype=np.float64)
    if v.shape != (n,) or not np.all(np.isfinite(v)):
        raise ValueError(f"mission: {where}{key} must be {n} finite numbers, got {d[key]!r}")
    return v


def _num(d, key, lo, hi, where="", default=None):
    if key not in d and default is not None:
        return float(default)
    if key not in d:
        raise ValueError(f"mission: {where}{key} is missing")
    v = float(d[key])
    if not (lo <= v <= hi):
        raise ValueError(f"mission: {where}{key} = {v} is outside the allowed range [{lo}, {hi}]")
    return v


def mission_from_dict(d: dict) -> Mission:
    """Parse and validate a mission dict (see the module docstring)."""
    unknown = set(d) - _KEYS
    if unknown:
        raise ValueError(f"mission: unknown keys {sorted(unknown)}; allowed: {sorted(_KEYS)}")
    if d.get("format", FORMAT) != FORMAT:
        raise ValueError(f"mission: format = {d.get('format')!r}; supported: {FORMAT!r}")
    name = str(d.get("name", ""))
    if not re.fullmatch(r"[A-Za-z0-9_\-]+", name):
        raise ValueError(f"mission: name = {name!r} must match [A-Za-z0-9_-]+")
    b = _vec(d, "bounds", 4, "")
    if not (b[0] < b[1] and b[2] < b[3]) or np.abs(b).max() > 50.0:
        raise ValueError(f"mission: bounds = {b.tolist()} must be [xmin, xmax, ymin, ymax] with "
                         "min < max, within [-50, 50] m")
    terrain = str(d.get("terrain", "flat"))
    if terrain not in ("flat", "rough", "slope", "mixed"):
        raise ValueError(f"mission: terrain = {terrain!r}; allowed: flat, rough, slope, mixed")
    robot, box = d.get("robot", {}), d.get("box", {})
    pose = np.concatenate([_vec(robot, "pos", 2, "robot."), [_num(robot, "yaw", -7, 7,
                                                                  "robot.", 0.0)]])
    obstacles = []
    for i, o in enumerate(d.get("obstacles", [])):
        w = f"obstacles[{i}]."
        c, s = _vec(o, "center", 2, w), _vec(o, "size", 2, w)
        if s.min() <= 0 or s.max() > 100:
            raise ValueError(f"mission: {w}size = {s.tolist()} must be in (0, 100] m")
        obstacles.append([*c, *s, _num(o, "height", 1e-3, 100.0, w), _num(o, "yaw", -7, 7, w,
                                                                            0.0)])
    planner = PlannerConfig(**d.get("planner", {})).validate()
    m = Mission(name=name, bounds=tuple(float(x) for x in b), robot_pose=pose,
                box_pos=_vec(box, "pos", 2, "box."), box_size=_num(box, "size", 0.05, 2.0, "box."),
                box_mass=_num(box, "mass", 0.1, 100.0, "box."), goal=_vec(d, "goal", 2, ""),
                obstacles=np.asarray(obstacles, dtype=np.float64).reshape(-1, 6),
                episode_s=_num(d, "episode_s", 1.0, 3600.0, "", 40.0), terrain=terrain,
                description=str(d.get("description", "")), planner=planner)
    if "corridors" in d:
        cs = d["corridors"]
        if not cs:
            raise ValueError("mission: corridors must hold at least one corridor")
        m.corridors = np.asarray([c["vertices"] for c in cs], dtype=np.float64)
        m.local_goals = np.asarray([c["local_goal"] for c in cs], dtype=np.float64)
        if m.corridors.shape[1:] != (4, 2) or m.local_goals.shape[1:] != (2,):
            raise ValueError("mission: each corridor needs 4 [x, y] vertices and a local_goal")
    return m


def mission_to_dict(m: Mission) -> dict:
    """The JSON form of a mission (inverse of :func:`mission_from_dict`)."""
    d = {"format": FORMAT, "name": m.name, "description": m.description,
         "bounds": list(m.bounds), "terrain": m.terrain, "episode_s": m.episode_s,
         "robot": {"pos": m.robot_pose[:2].tolist(), "yaw": float(m.robot_pose[2])},
         "box": {"pos": m.box_pos.tolist(), "size": m.box_size, "mass": m.box_mass},
         "goal": m.goal.tolist(),
         "obstacles": [{"center": o[:2].tolist(), "size": o[2:4].tolist(), "height": o[4],
                        "yaw": o[5]} for o in m.obstacles]}
    if m.planner != PlannerConfig():  # only the fields that differ from the defaults
        default = dataclasses.asdict(PlannerConfig())
        d["planner"] = {k: v for k, v in dataclasses.asdict(m.planner).items() if default[k] != v}
    if m.corridors is not None:
        d["corridors"] = [{"vertices": c.tolist(), "local_goal": g.tolist()}
                          for c, g in zip(m.corridors, m.local_goals)]
    return d


def dumps_mission(m: Mission) -> str:
    """JSON text of a mission, numeric lists kept on one line."""
    text = json.dumps(mission_to_dict(m), indent=2)
    # fold every innermost list of numbers onto one line
    return re.sub(r"\[\s*([-0-9.eE+,\s]+?)\s*\]",
                  lambda g: "[" + ", ".join(x.strip() for x in g.group(1).split(",")) + "]", text)


def packaged_missions() -> dict[str, Path]:
    """{name: path} of the missions shipped in ``corridorpush/missions``."""
    root = resources.files("corridorpush") / "missions"
    return {Path(str(p)).stem: Path(str(p)) for p in root.iterdir() if str(p).endswith(".json")}


def load_mission(path_or_name: str | Path) -> Mission:
    """A mission from a JSON file, or by the name of a packaged mission."""
    p = Path(path_or_name)
    if not p.is_file():
        shipped = packaged_missions()
        if str(path_or_name) not in shipped:
            raise ValueError(f"mission = {str(path_or_name)!r} is neither a file nor a packaged "
                             f"mission ({', '.join(sorted(shipped))})")
        p = shipped[str(path_or_name)]
    try:
        d = json.loads(p.read_text())
    except json.JSONDecodeError as e:
        raise ValueError(f"mission file {str(p)!r} is not valid JSON: {e}") from None
    return mission_from_dict(d)


def mission_config(m: Mission, base: SimConfig | None = None, num_envs: int = 1,
                   num_corridors: int = 1) -> SimConfig:
    """The SimConfig of a mission: obstacles, terrain, the mission's box, no randomisation
    (the paper: default physical properties), the episode length."""
    cfg = copy.deepcopy(base) if base is not None else preset("full")
    half = cfg.terrain.patch_size / 2
    if m.terrain != "flat" and max(abs(b) for b in m.bounds) > half:
        raise ValueError(f"mission {m.name!r}: bounds {list(m.bounds)} leave the terrain patch "
                         f"[-{half}, {half}] m (terrain.patch_size); use terrain 'flat' or a "
                         "larger terrain.patch_size")
    cfg.obstacles = tuple(tuple(float(x) for x in o) for o in m.obstacles)
    cfg.terrain = dataclasses.replace(cfg.terrain, kind=m.terrain)
    off = cfg.rand.off()
    cfg.rand = dataclasses.replace(off, box_size=(m.box_size, m.box_size),
                                   box_mass=(m.box_mass, m.box_mass))
    cfg.num_envs = int(num_envs)
    cfg.max_corridors = max(int(cfg.max_corridors), int(num_corridors))
    cfg.episode_length_s = m.episode_s + 10 * cfg.policy_dt  # see harness.evaluate
    return cfg.validate()


@dataclass
class MissionResult:
    mission: Mission
    plan: Plan
    trajectories: metrics.Trajectories
    outcomes: metrics.Outcomes
    summary: dict

    def to_dict(self) -> dict:
        return {"mission": self.mission.name, "summary": self.summary,
                "runs": [self.outcomes.row(i) for i in range(len(self.outcomes.arrived))],
                "corridors": self.plan.corridors.tolist(),
                "local_goals": self.plan.local_goals.tolist()}


def check_repeats(repeats) -> int:
    """Envs per mission as an int in [1, 4096], else a ValueError naming ``repeats``."""
    return check_int("repeats", repeats, 1, 4096)


def run_mission(m: Mission, policy, cfg: SimConfig | None = None, device="cpu", seed: int = 0,
                repeats: int = 1, arrival_tolerance: float = 0.25, episode_s: float | None = None,
                sim_factory=None) -> MissionResult:
    """Plan ``m``, run ``repeats`` envs of it (same task, different noise streams) and score:
    reached the final goal, first arrival time, corridor violation time, obstacle contact steps."""
    n = check_repeats(repeats)
    metrics.check_arrival_tolerance(arrival_tolerance)    # before the rollout, not after it
    plan = m.plan()
    k = len(plan.corridors)
    cfg = mission_config(m, cfg, n, k)
    horizon = harness.check_episode_s(m.episode_s if episode_s is None else episode_s,
                                      cfg.policy_dt)
    cfg.episode_length_s = horizon + 10 * cfg.policy_dt
    steps = int(round(horizon / cfg.policy_dt))
    sim = (sim_factory or harness.make_sim)(cfg, n, device, seed)
    ids = np.arange(n)
    sim.set_task(ids, np.repeat(plan.corridors[None], n, 0), np.repeat(m.goal[None], n, 0),
                 local_goals=np.repeat(plan.local_goals[None], n, 0),
                 robot_pose=np.repeat(m.robot_pose[None], n, 0),
                 box_pos=np.repeat(m.box_pos[None], n, 0))
    obs = sim.reset()
    harness.check_spawn(sim, m.robot_pose[None, :2], m.box_pos[None])
    traj = harness.rollout(sim, policy, steps, detail_ids=ids, obs=obs)
    out = metrics.score(traj, np.repeat(m.goal[None], n, 0), arrival_tolerance)
    summary = {**metrics.summarize(out), "corridors": k,
               "corridors_reached_mean": float(np.mean(out.max_seq_index + 1)),
               "obstacle_contact_steps_mean": float(out.obstacle_contact_steps.mean()),
               "episode_s": horizon, "arrival_tolerance": float(arrival_tolerance)}
    return MissionResult(mission=m, plan=plan, trajectories=traj, outcomes=out, summary=summary)
