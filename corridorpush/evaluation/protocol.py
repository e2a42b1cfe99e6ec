"""Table XI trial generation (section IV-A.2): seeded NumPy, one array set for all cells.

Per trial (all lengths in metres, env-local frame, robot at the origin before centring):

* robot yaw ~ U[-pi, pi); box at ``box_distance`` (1.5 m) from the robot in a direction within
  ``box_bearing`` of the robot heading (default pi: any direction);
* final goal at U[goal_distance] = U[1.0, 4.0] m from the box in a uniform direction;
* ``goal_inside ~ Bernoulli(p_level)`` with p = 0.95 (Level 1) or 0.10 (Level 2);
* the trial corridor C0: orientation theta ~ U[0, pi), the bounding box in that frame of the robot
  and the box (and of the goal when ``goal_inside``), each side pushed out by U[extent] (the
  "randomly sized" part), then grown by Size on every side. For an outside trial the goal is
  redrawn until it lies outside C0.
* Goal outside C0 (our reading, docs/evaluation.md): a two-corridor sequence. Local goal 0 is the
  point of C0 nearest the goal after shrinking C0 by the largest box half-edge ``box_half``;
  C1 is aligned with ``g0 -> goal`` and is the bounding box of ``g0``, the goal and the robot's
  pushing stance ``g0 - stance_distance * unit(g0 - box)`` grown by the same Size. C1 holds g0, so
  C0 and C1 overlap; the Sim switches to C1 when the box reaches g0 (``set_task`` sequence).
  Where the box starts within ``switch_tolerance`` of g0 (the Sim's local-goal tolerance) the
  switch comes at the first step, with the robot at its spawn, not behind the box: C1 then holds
  the robot's spawn as well (without it such a trial is lost at its first step by any policy;
  ``switch_tolerance=0`` gives the trials of sessions 28-36, which had them).

Finally every trial is shifted so that the centre of the bounding box of robot, box and goal is the
env origin (the task fits the terrain patch).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..config import check_int, check_seed
from .planner import frame_extents, frame_rectangle, points_inside, rect_from_extents, unit

LEVEL_INSIDE_FRACTION = {1: 0.95, 2: 0.10}
"""Share of goals inside the trial corridor C0 per level (section IV-A.2)."""
PAPER_SIZES = (0.3, 0.4, 0.5)


@dataclass
class TrialSet:
    """Arrays of n trials (one env each); cells are blocks of ``trials`` consecutive envs."""

    size: np.ndarray
    """(n,) corridor growth Size of the trial's cell [m]."""
    level: np.ndarray
    """(n,) int: 1 or 2."""
    cell: np.ndarray
    """(n,) int: cell index (size-major, then level)."""
    robot_pose: np.ndarray
    """(n, 3): spawn x, y [m], yaw [rad], env-local."""
    box_pos: np.ndarray
    """(n, 2): box spawn [m]."""
    goal: np.ndarray
    """(n, 2): final goal [m]."""
    goal_inside: np.ndarray
    """(n,) bool: the goal lies in C0."""
    seq_len: np.ndarray
    """(n,) int: 1 (goal in C0) or 2."""
    corridors: np.ndarray
    """(n, 2, 4, 2): C0 and C1 (CCW); where seq_len is 1, C1 repeats C0 and is unused."""
    local_goals: np.ndarray
    """(n, 2, 2): local goal of C0 and C1; the one of the last used corridor is the goal."""

    def __len__(self) -> int:
        return len(self.size)

    @property
    def cells(self) -> list[tuple[float, int]]:
        """(size, level) of each cell, in cell index order."""
        out = {}
        for c, s, lv in zip(self.cell, self.size, self.level):
            out.setdefault(int(c), (float(s), int(lv)))
        return [out[c] for c in sorted(out)]


def _check(name, v, lo, hi):
    v = float(v)
    if not (math.isfinite(v) and lo <= v <= hi):
        raise ValueError(f"{name} = {v} is outside the allowed range [{lo}, {hi}]")
    return v


def nearest_inside(corridor_ext, axis, p, inset: float) -> np.ndarray:
    """Point of the rectangle (extents in the frame of ``axis``) shrunk by ``inset`` nearest to
    ``p``; an axis narrower than ``2 inset`` collapses to its middle [m]."""
    lo_a, hi_a, lo_b, hi_b = corridor_ext
    d = unit(axis)
    n = np.array([-d[1], d[0]])

    def clamp(x, lo, hi):
        lo, hi = lo + inset, hi - inset
        return 0.5 * (lo + hi) if lo > hi else min(max(x, lo), hi)

    return clamp(float(p @ d), lo_a, hi_a) * d + clamp(float(p @ n), lo_b, hi_b) * n


def _one_trial(rng: np.random.Generator, size: float, inside: bool, box_distance: float,
               box_bearing: float, goal_distance, extent, box_half: float, stance: float,
               max_tries: int = 1000, goal_bearing: float = math.pi,
               corridor_axis: str = "random", switch_tolerance: float = 0.25):
    yaw = rng.uniform(-math.pi, math.pi)
    bearing = yaw + rng.uniform(-box_bearing, box_bearing)
    robot = np.zeros(2)
    box = robot + box_distance * np.array([math.cos(bearing), math.sin(bearing)])
    for _ in range(max_tries):
        # the same draws whatever the options, so that they change one thing at a time
        phi = rng.uniform(-math.pi, math.pi)
        if goal_bearing < math.pi:
            phi = bearing + phi * goal_bearing / math.pi
        goal = box + rng.uniform(*goal_distance) * np.array([math.cos(phi), math.sin(phi)])
        theta = rng.uniform(0.0, math.pi)
        if corridor_axis == "push":
            theta = math.atan2(goal[1] - box[1], goal[0] - box[0])
        axis = np.array([math.cos(theta), math.sin(theta)])
        pts = np.stack([robot, box, goal] if inside else [robot, box])
        lo_a, hi_a, lo_b, hi_b = frame_extents(pts, axis)
        e = rng.uniform(extent[0], extent[1], size=4)
        ext0 = (lo_a - e[0] - size, hi_a + e[1] + size, lo_b - e[2] - size, hi_b + e[3] + size)
        c0 = rect_from_extents(axis, *ext0)
        if inside or not points_inside(goal, c0):
            break
    else:  # pragma: no cover - needs extent far larger than goal_distance
        raise ValueError("could not draw a goal outside the trial corridor; lower extent")
    if inside:
        return yaw, robot, box, goal, [c0, c0], [goal, goal], 1
    g0 = nearest_inside(ext0, axis, goal, box_half)
    stance_pt = g0 - stance * unit(g0 - box) if np.linalg.norm(g0 - box) > 1e-9 else g0
    pts1 = [g0, goal, stance_pt]
    if np.linalg.norm(g0 - box) <= switch_tolerance:   # switched at once: the robot at its spawn
        pts1.append(robot)
    c1 = frame_rectangle(np.stack(pts1), goal - g0, size)
    return yaw, robot, box, goal, [c0, c1], [g0, goal], 2


def check_trials(trials: int) -> int:
    """Trials per (size, level) cell as an int, or a ValueError naming ``trials`` and its range.
    A fraction (1.5) or a bool is refused, not truncated."""
    return check_int("trials", trials, 1, 100000)


def make_trials(sizes=PAPER_SIZES, levels=(1, 2), trials: int = 216, seed: int = 0, *,
                box_distance: float = 1.5, box_bearing: float = math.pi,
                goal_distance=(1.0, 4.0), extent=(0.0, 0.5), box_half: float = 0.3,
                stance_distance: float = 0.6, inside_fraction: dict | None = None,
                goal_bearing: float = math.pi, corridor_axis: str = "random",
                switch_tolerance: float = 0.25) -> TrialSet:
    """Trials for every (size, level) cell, ``trials`` each, cell order size-major then level.
    Seeded: the same arguments give the same arrays. Lengths in metres.

    Two knobs leave the paper's protocol to probe a policy (``bench/protocol_probe.py``), with
    the same random draws: ``goal_bearing`` [rad], the half-angle of the box->goal direction about
    the robot->box line (pi: any direction, the paper's); ``corridor_axis``: ``random`` (C0's
    orientation ~ U[0, pi), the paper's) or ``push`` (C0 turned onto the box->goal line, as the
    training corridors of section III-B are). ``switch_tolerance`` [m]: the Sim's local-goal
    tolerance (``CorridorConfig.goal_tolerance``; the harness passes it), below which a
    two-corridor trial switches at its first step (module doc)."""
    sizes = [_check("sizes[]", s, 0.0, 5.0) for s in sizes]
    frac = dict(LEVEL_INSIDE_FRACTION if inside_fraction is None else inside_fraction)
    for lv in levels:
        if int(lv) not in frac:
            raise ValueError(f"levels: {lv!r} is not a level; allowed: {sorted(frac)}")
        _check(f"inside_fraction[{lv}]", frac[int(lv)], 0.0, 1.0)
    check_trials(trials)
    if not sizes or not levels:
        raise ValueError("sizes and levels need at least one value each")
    _check("box_distance", box_distance, 0.0, 20.0)
    _check("box_bearing", box_bearing, 0.0, math.pi)
    _check("goal_distance[0]", goal_distance[0], 0.0, 50.0)
    _check("goal_distance[1]", goal_distance[1], goal_distance[0], 50.0)
    _check("extent[0]", extent[0], 0.0, 10.0)
    _check("extent[1]", extent[1], extent[0], 10.0)
    _check("box_half", box_half, 0.0, 2.0)
    _check("stance_distance", stance_distance, 0.0, 5.0)
    _check("goal_bearing", goal_bearing, 0.0, math.pi)
    _check("switch_tolerance", switch_tolerance, 0.0, 5.0)
    if corridor_axis not in ("random", "push"):
        raise ValueError(f"corridor_axis = {corridor_axis!r}; allowed: random, push")
    check_seed(seed)

    rng = np.random.default_rng(int(seed))
    rows = []
    cell = 0
    for s in sizes:
        for lv in levels:
            inside = rng.random(int(trials)) < frac[int(lv)]
            for k in range(int(trials)):
                yaw, robot, box, goal, cs, gs, sl = _one_trial(
                    rng, s, bool(inside[k]), box_distance, box_bearing, goal_distance, extent,
                    box_half, stance_distance, goal_bearing=goal_bearing,
                    corridor_axis=corridor_axis, switch_tolerance=switch_tolerance)
                # centre the task on the env origin (terrain patch centre)
                pts = np.stack([robot, box, goal])
                shift = -0.5 * (pts.min(axis=0) + pts.max(axis=0))
                rows.append((s, int(lv), cell, (*(robot + shift), yaw), box + shift,
                             goal + shift, bool(inside[k]), sl, np.stack(cs) + shift,
                             np.stack(gs) + shift))
            cell += 1
    col = list(zip(*rows))
    return TrialSet(size=np.array(col[0], dtype=np.float64), level=np.array(col[1]),
                    cell=np.array(col[2]), robot_pose=np.array(col[3], dtype=np.float64),
                    box_pos=np.array(col[4]), goal=np.array(col[5]),
                    goal_inside=np.array(col[6], dtype=bool), seq_len=np.array(col[7]),
                    corridors=np.array(col[8]), local_goals=np.array(col[9]))


def task_groups(trials: TrialSet):
    """``[(env_ids, corridors (n, S, 4, 2), local_goals (n, S, 2))]``: one group per sequence
    length S, the shape ``Sim.set_task`` takes."""
    out = []
    for s in sorted(set(int(x) for x in trials.seq_len)):
        ids = np.nonzero(trials.seq_len == s)[0]
        out.append((ids, trials.corridors[ids, :s], trials.local_goals[ids, :s]))
    return out
