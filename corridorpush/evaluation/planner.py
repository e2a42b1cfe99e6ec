"""Corridor planner: obstacle map -> chain of overlapping obstacle-free rectangles with local goals.

Pure NumPy, host side (planning happens once per mission, before any simulation).

Pipeline (docs/evaluation.md, "Planner"):

1. **Footprint inflation.** Corridors constrain two *points*, the robot base and the box centre.
   A rectangle is obstacle-free when every obstacle is at least the footprint radius
   ``rho = max(robot_radius, box_size / sqrt(2))`` away from it, so that the robot (a disc of
   ``robot_radius`` about its base) and the box (any yaw: a disc of its circumradius) stay clear
   wherever their reference points are inside.
2. **Grid A-star** (8-connected, no corner cutting, octile heuristic) for the *box* from its start
   to the goal on a grid whose blocked cells are closer than ``rho + clearance`` to an obstacle.
3. **Shortcutting**: greedy line of sight on the exact geometry gives waypoints
   ``w_0 = box start, ..., w_K = goal``.
4. **Rectangles**: segment ``i`` (``w_{i-1} -> w_i``) seeds a rectangle aligned with it: the
   bounding box, in the segment frame, of its end points plus the robot start (first segment) or the
   robot's spot at the switch, ``w_{i-1} - stance_distance * d_{i-1} +- stance_lateral * n_{i-1}``
   (later segments), so the robot is inside the new corridor when it becomes active. Where the
   segment frame cannot hold that spot clear of the obstacles, frames turned by up to 30 degrees
   are tried (nearest first), then the spot is pulled in towards ``w_{i-1}``. Each side then
   grows in ``grow_step`` increments (round robin) while the rectangle stays obstacle-free,
   inside the map bounds and within ``max_margin`` of the seed (the policy was trained on
   margins of 0.2-0.6 m).
5. Local goal of rectangle ``i`` is ``w_i``; it lies in rectangles ``i`` and ``i + 1`` (both seeds
   hold it), which makes the chain connected.

Geometry conventions are those of ``corridorpush/task_state.py``: vertices CCW, edge ``i`` from
vertex ``i`` to ``i + 1``, signed distance negative inside. Obstacles are ``(cx, cy, size_x, size_y,
height, yaw)`` as in ``SimConfig.obstacles`` (full edge lengths [m], yaw [rad]).
"""

from __future__ import annotations

import heapq
import math
from dataclasses import dataclass, field

import numpy as np

EPS = 1e-9


# ------------------------------------------------------------------------------- rectangles
def unit(v) -> np.ndarray:
    """(2,) unit vector of ``v``; +x for a zero vector."""
    v = np.asarray(v, dtype=np.float64)
    n = float(np.hypot(v[0], v[1]))
    return np.array([1.0, 0.0]) if n < EPS else v / n


AXIS_TURNS = tuple(math.radians(a) for a in (0, 10, -10, 20, -20, 30, -30))
"""Turns [rad] of a later corridor's frame from its segment that the planner tries, nearest
first, when the segment's own frame cannot hold the robot's spot at the switch (module doc)."""


def turn(v, angle: float) -> np.ndarray:
    """(2,) ``unit(v)`` turned counter-clockwise by ``angle`` [rad]."""
    d = unit(v)
    c, s = math.cos(angle), math.sin(angle)
    return np.array([c * d[0] - s * d[1], s * d[0] + c * d[1]])


def rect_from_extents(axis, lo_a: float, hi_a: float, lo_b: float, hi_b: float) -> np.ndarray:
    """(4, 2) CCW vertices of the rectangle ``[lo_a, hi_a] x [lo_b, hi_b]`` in the frame
    ``(d, n)``, ``d = unit(axis)``, ``n = (-d_y, d_x)`` (d rotated +90 deg) [m]."""
    d = unit(axis)
    n = np.array([-d[1], d[0]])
    # v0 = lo_a d + lo_b n, v1 = hi_a d + lo_b n, v2 = hi_a d + hi_b n, v3 = lo_a d + hi_b n: CCW
    return np.stack([lo_a * d + lo_b * n, hi_a * d + lo_b * n,
                     hi_a * d + hi_b * n, lo_a * d + hi_b * n])


def frame_extents(points, axis) -> tuple[float, float, float, float]:
    """(lo_a, hi_a, lo_b, hi_b): bounding box of ``points`` (k, 2) projected on ``d = unit(axis)``
    and its left normal ``n`` [m]."""
    p = np.atleast_2d(np.asarray(points, dtype=np.float64))
    d = unit(axis)
    a = p @ d                       # projection on d
    b = p @ np.array([-d[1], d[0]])  # projection on n
    return float(a.min()), float(a.max()), float(b.min()), float(b.max())


def frame_rectangle(points, axis, margin: float = 0.0) -> np.ndarray:
    """(4, 2) CCW rectangle: bounding box of ``points`` in the frame of ``axis`` grown by
    ``margin`` on every side (the paper's corridor construction) [m]."""
    lo_a, hi_a, lo_b, hi_b = frame_extents(points, axis)
    m = float(margin)
    return rect_from_extents(axis, lo_a - m, hi_a + m, lo_b - m, hi_b + m)


def edge_distances(points, verts) -> np.ndarray:
    """(..., 4) signed distance of ``points`` (..., 2) to each edge of the CCW polygon ``verts``
    (4, 2), or of point k to polygon k for a batch ``verts`` (N, 4, 2) and ``points`` (N, 2):
    ``d_i = (p - v_i) . n_i``, ``n_i`` the outward unit normal; negative inside [m]."""
    v = np.asarray(verts, dtype=np.float64)
    e = np.roll(v, -1, axis=-2) - v                         # edge i: v_i -> v_{i+1}
    nrm = np.stack([e[..., 1], -e[..., 0]], axis=-1)        # outward for CCW: (e_y, -e_x)
    nrm = nrm / np.maximum(np.linalg.norm(nrm, axis=-1, keepdims=True), EPS)
    p = np.asarray(points, dtype=np.float64)[..., None, :]  # (..., 1, 2)
    return np.sum((p - v) * nrm, axis=-1)


def points_inside(points, verts, tol: float = 0.0) -> np.ndarray:
    """(...,) bool: inside the convex CCW polygon (on an edge counts): max_i d_i <= tol."""
    return edge_distances(points, verts).max(axis=-1) <= tol


def is_ccw_convex(verts) -> bool:
    """True when the 4 vertices form a convex, counter-clockwise polygon of non-zero area."""
    v = np.asarray(verts, dtype=np.float64)
    e = np.roll(v, -1, axis=0) - v
    cross = e[:, 0] * np.roll(e, -1, axis=0)[:, 1] - e[:, 1] * np.roll(e, -1, axis=0)[:, 0]
    return bool(np.all(cross > EPS))


def obstacle_vertices(ob) -> np.ndarray:
    """(4, 2) CCW footprint of an obstacle ``(cx, cy, size_x, size_y, height, yaw)`` [m]."""
    cx, cy, sx, sy, _, yaw = (float(x) for x in ob)
    d = np.array([math.cos(yaw), math.sin(yaw)])
    return rect_from_extents(d, -sx / 2, sx / 2, -sy / 2, sy / 2) + np.array([cx, cy])


def point_obstacle_distance(points, obstacles) -> np.ndarray:
    """(M, K) distance of points (M, 2) to each obstacle footprint (K obstacles); 0 inside [m].
    In the obstacle frame q = |R^T (p - c)| - h, distance = |max(q, 0)|."""
    p = np.atleast_2d(np.asarray(points, dtype=np.float64))
    obs = np.asarray(obstacles, dtype=np.float64).reshape(-1, 6)
    if len(obs) == 0:
        return np.full((len(p), 0), np.inf)
    rel = p[:, None, :] - obs[None, :, :2]                   # (M, K, 2)
    c, s = np.cos(obs[:, 5]), np.sin(obs[:, 5])
    lx = np.abs(rel[..., 0] * c + rel[..., 1] * s) - obs[:, 2] / 2   # R^T rel, x
    ly = np.abs(-rel[..., 0] * s + rel[..., 1] * c) - obs[:, 3] / 2  # R^T rel, y
    return np.hypot(np.maximum(lx, 0.0), np.maximum(ly, 0.0))


def _point_segment_distance(p, a, b) -> np.ndarray:
    """(M,) distance of points p (M, 2) to the segment a-b (zero length allowed)."""
    ab = b - a
    t = np.clip(((p - a) @ ab) / max(float(ab @ ab), EPS), 0.0, 1.0)
    return np.linalg.norm(p - (a + t[:, None] * ab), axis=1)


def _separated(P: np.ndarray, Q: np.ndarray) -> bool:
    """Separating-axis test for convex polygons (edge normals of both; degenerate edges skipped)."""
    for poly in (P, Q):
        e = np.roll(poly, -1, axis=0) - poly
        for ex, ey in e:
            if ex * ex + ey * ey < EPS * EPS:
                continue
            axis = np.array([ey, -ex])
            a, b = P @ axis, Q @ axis
            if a.max() < b.min() - EPS or b.max() < a.min() - EPS:
                return True
    return False


def convex_distance(P, Q) -> float:
    """Distance between convex polygons (k, 2) and (l, 2), 0 where they overlap [m]. Degenerate
    polygons (segments, points) are allowed. Disjoint: min over vertex-to-edge distances."""
    P = np.atleast_2d(np.asarray(P, dtype=np.float64))
    Q = np.atleast_2d(np.asarray(Q, dtype=np.float64))
    if not _separated(P, Q):
        return 0.0
    best = math.inf
    for A, B in ((P, Q), (Q, P)):
        for i in range(len(B)):
            best = min(best, float(_point_segment_distance(A, B[i], B[(i + 1) % len(B)]).min()))
    return best


def obstacle_clearance(poly, obstacles) -> float:
    """Smallest distance from the polygon (k, 2) to any obstacle footprint (inf: no obstacles)."""
    obs = np.asarray(obstacles, dtype=np.float64).reshape(-1, 6)
    return min((convex_distance(poly, obstacle_vertices(o)) for o in obs), default=math.inf)


# ------------------------------------------------------------------------------- planner
@dataclass
class PlannerConfig:
    """Planner parameters (lengths in metres)."""

    resolution: float = 0.1
    """Grid cell edge of the A* search."""
    robot_radius: float = 0.40
    """Robot footprint radius about the base origin (Go2: head front at 0.34 m, hips at 0.19 m)."""
    clearance: float = 0.25
    """Extra distance kept between the A* path and the inflated obstacles (>= resolution)."""
    max_margin: float = 0.6
    """A side grows at most this far beyond the seed rectangle."""
    grow_step: float = 0.05
    stance_distance: float = 0.7
    """Robot base behind the local goal when the box reaches it and the next corridor becomes
    active: the box up to the Sim's 0.25 m switch tolerance short of the goal, the base about
    0.45 m behind a 0.6 m box's centre while it pushes (shipped policy, dogleg, session 33:
    0.67-0.69 m); seeds the next corridor (module doc)."""
    stance_lateral: float = 0.15
    """Half-width [m] across the previous segment of the robot's spot at the switch that the next
    corridor's seed holds (measured offsets of up to 0.13 m, session 33)."""
    max_corridors: int = 8

    def validate(self) -> "PlannerConfig":
        for name, lo, hi in (("resolution", 0.01, 1.0), ("robot_radius", 0.0, 2.0),
                             ("max_margin", 0.0, 5.0), ("grow_step", 0.005, 1.0),
                             ("stance_distance", 0.0, 3.0), ("stance_lateral", 0.0, 1.0)):
            v = float(getattr(self, name))
            if not (lo <= v <= hi):
                raise ValueError(f"planner.{name} = {v} is outside the allowed range [{lo}, {hi}]")
        if not (self.resolution <= self.clearance <= 2.0):
            raise ValueError(f"planner.clearance = {self.clearance} is outside the allowed range "
                             f"[resolution = {self.resolution}, 2.0]")
        if not (1 <= int(self.max_corridors) <= 64):
            raise ValueError(f"planner.max_corridors = {self.max_corridors} is outside [1, 64]")
        return self


@dataclass
class Plan:
    corridors: np.ndarray
    """(K, 4, 2) CCW rectangles, env-local [m]."""
    local_goals: np.ndarray
    """(K, 2) local goal of each corridor (the last is the final goal) [m]."""
    waypoints: np.ndarray
    """(K + 1, 2) box waypoints: start, ..., goal [m]."""
    footprint_radius: float
    """rho: every corridor keeps at least this far from every obstacle [m]."""
    grid_path: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    """(M, 2) raw A* cell centres (empty for hand-given corridors) [m]."""


def footprint_radius(robot_radius: float, box_size: float) -> float:
    """rho = max(robot radius, box circumradius in the plane = edge / sqrt(2)) [m]."""
    return max(float(robot_radius), float(box_size) / math.sqrt(2.0))


def astar(free: np.ndarray, start: tuple[int, int], goal: tuple[int, int]):
    """8-connected A* on a boolean grid ``free`` (nx, ny); diagonal steps need both orthogonal
    neighbours free. Returns the list of cells from start to goal, or None."""
    nx, ny = free.shape
    moves = [(1, 0, 1.0), (-1, 0, 1.0), (0, 1, 1.0), (0, -1, 1.0), (1, 1, math.sqrt(2)),
             (1, -1, math.sqrt(2)), (-1, 1, math.sqrt(2)), (-1, -1, math.sqrt(2))]

    def h(c):  # octile distance: max + (sqrt 2 - 1) min
        dx, dy = abs(c[0] - goal[0]), abs(c[1] - goal[1])
        return max(dx, dy) + (math.sqrt(2) - 1.0) * min(dx, dy)

    g = {start: 0.0}
    parent = {start: None}
    heap = [(h(start), 0.0, start)]
    while heap:
        _, gc, c = heapq.heappop(heap)
        if c == goal:
            path = [c]
            while parent[path[-1]] is not None:
                path.append(parent[path[-1]])
            return path[::-1]
        if gc > g[c] + EPS:
            continue
        for dx, dy, cost in moves:
            n = (c[0] + dx, c[1] + dy)
            if not (0 <= n[0] < nx and 0 <= n[1] < ny) or not free[n]:
                continue
            if dx and dy and not (free[c[0] + dx, c[1]] and free[c[0], c[1] + dy]):
                continue
            ng = gc + cost
            if ng < g.get(n, math.inf) - EPS:
                g[n], parent[n] = ng, c
                heapq.heappush(heap, (ng + h(n), ng, n))
    return None


def _check_point(name: str, p, obstacles, rho: float, bounds):
    p = np.asarray(p, dtype=np.float64)
    if p.shape != (2,) or not np.all(np.isfinite(p)):
        raise ValueError(f"{name} must be a finite (x, y) pair, got {p!r}")
    xmin, xmax, ymin, ymax = bounds
    if not (xmin <= p[0] <= xmax and ymin <= p[1] <= ymax):
        raise ValueError(f"{name} = {p.tolist()} is outside the map bounds x in [{xmin}, {xmax}], "
                         f"y in [{ymin}, {ymax}]")
    d = point_obstacle_distance(p, obstacles)
    if d.size and d.min() < rho - 1e-6:
        raise ValueError(f"{name} = {p.tolist()} is {d.min():.3f} m from obstacle "
                         f"{int(d.argmin())}; it must be at least the footprint radius "
                         f"{rho:.3f} m away")
    return p


def _shortcut(points: np.ndarray, obstacles, min_dist: float) -> np.ndarray:
    """Greedy line of sight: from each kept point jump to the farthest visible later point."""
    keep, i = [points[0]], 0
    while i < len(points) - 1:
        j = len(points) - 1
        while j > i + 1 and obstacle_clearance(points[[i, j]], obstacles) < min_dist:
            j -= 1
        keep.append(points[j])
        i = j
    return np.asarray(keep)


def _grow(axis, ext, obstacles, rho, bounds, cfg: PlannerConfig):
    """Grow the seed extents (lo_a, hi_a, lo_b, hi_b) side by side while free and in bounds."""
    xmin, xmax, ymin, ymax = bounds

    def excess(r):  # how far the rectangle pokes out of the map bounds
        return max(0.0, float(np.max(np.concatenate([xmin - r[:, 0], r[:, 0] - xmax,
                                                     ymin - r[:, 1], r[:, 1] - ymax]))))

    ext = list(ext)
    seed_excess = excess(rect_from_extents(axis, *ext))
    grown = [0.0, 0.0, 0.0, 0.0]
    active = [True, True, True, True]
    sign = (-1.0, 1.0, -1.0, 1.0)  # lo sides move down, hi sides up
    while any(active):
        for k in range(4):
            if not active[k]:
                continue
            step = min(cfg.grow_step, cfg.max_margin - grown[k])
            if step <= EPS:
                active[k] = False
                continue
            trial = list(ext)
            trial[k] += sign[k] * step
            r = rect_from_extents(axis, *trial)
            if obstacle_clearance(r, obstacles) >= rho and excess(r) <= seed_excess + EPS:
                ext, grown[k] = trial, grown[k] + step
            else:
                active[k] = False
    return ext


def plan_corridors(obstacles, robot_start, box_start, goal, box_size: float, bounds,
                   cfg: PlannerConfig | None = None) -> Plan:
    """Plan a corridor chain for pushing a box of edge ``box_size`` from ``box_start`` to
    ``goal`` with the robot starting at ``robot_start`` (x, y) among ``obstacles`` (K, 6), inside
    ``bounds`` = (xmin, xmax, ymin, ymax) [m]. Raises ValueError when no plan exists."""
    cfg = (cfg or PlannerConfig()).validate()
    obstacles = np.asarray(obstacles, dtype=np.float64).reshape(-1, 6)
    bounds = tuple(float(b) for b in bounds)
    if len(bounds) != 4 or bounds[0] >= bounds[1] or bounds[2] >= bounds[3]:
        raise ValueError(f"bounds must be (xmin, xmax, ymin, ymax) with min < max, got {bounds}")
    rho = footprint_radius(cfg.robot_radius, box_size)
    robot = _check_point("robot_start", np.asarray(robot_start, float)[:2], obstacles, rho, bounds)
    box = _check_point("box_start", box_start, obstacles, rho, bounds)
    goal = _check_point("goal", goal, obstacles, rho, bounds)

    # --- grid A* for the box (cells closer than rho + clearance to an obstacle are blocked)
    res = cfg.resolution
    xmin, xmax, ymin, ymax = bounds
    nx, ny = int(math.ceil((xmax - xmin) / res)), int(math.ceil((ymax - ymin) / res))
    xs, ys = xmin + (np.arange(nx) + 0.5) * res, ymin + (np.arange(ny) + 0.5) * res
    centres = np.stack(np.meshgrid(xs, ys, indexing="ij"), axis=-1).reshape(-1, 2)
    dist = point_obstacle_distance(centres, obstacles)
    free = (dist.min(axis=1) if dist.shape[1] else np.full(len(centres), np.inf)) \
        >= rho + cfg.clearance
    free = free.reshape(nx, ny)

    def cell(p):
        return (min(nx - 1, int((p[0] - xmin) / res)), min(ny - 1, int((p[1] - ymin) / res)))

    c0, c1 = cell(box), cell(goal)
    free[c0] = free[c1] = True
    cells = astar(free, c0, c1)
    if cells is None:
        raise ValueError(f"no collision-free path for the box from {box.tolist()} to "
                         f"{goal.tolist()} with footprint radius {rho:.3f} m + clearance "
                         f"{cfg.clearance} m; widen the gaps or lower planner.clearance")
    grid_path = np.array([[xs[i], ys[j]] for i, j in cells])
    pts = np.concatenate([box[None], grid_path[1:-1], goal[None]]) if len(cells) > 1 \
        else np.stack([box, goal])
    # Lipschitz bound: between two cell centres >= rho + c apart, a segment of length <= res sqrt 2
    # keeps >= rho + c - res / sqrt 2 from every obstacle.
    way = _shortcut(pts, obstacles, rho + cfg.clearance - 0.71 * res)
    if np.linalg.norm(way[-1] - way[0]) < EPS:
        way = np.stack([box, goal])
    k = len(way) - 1
    if k > cfg.max_corridors:
        raise ValueError(f"the path needs {k} corridors; planner.max_corridors = "
                         f"{cfg.max_corridors} (also SimConfig.max_corridors) allows fewer")

    corridors = []
    for i in range(1, k + 1):
        seg_axis = unit(way[i] - way[i - 1])
        if i == 1:  # robot start in the first corridor; its axis may follow robot -> w_1 instead
            candidates = [(seg_axis, [way[0], way[1], robot]),
                          (unit(way[1] - robot), [way[0], way[1], robot])]
        else:  # the robot's spot behind the box at the switch: in a turned frame if need be,
            # pulled in if no frame holds it clear of the obstacles
            d_prev = unit(way[i - 1] - way[i - 2])
            side = cfg.stance_lateral * np.array([-d_prev[1], d_prev[0]])
            spot = [-cfg.stance_distance * d_prev + side, -cfg.stance_distance * d_prev - side]
            candidates = [(turn(seg_axis, a), [way[i - 1], way[i]] + [way[i - 1] + f * q
                                                                       for q in spot])
                          for f in (1.0, 0.75, 0.5, 0.25, 0.0) for a in AXIS_TURNS]
        seed = None
        for axis, pts_i in candidates:
            ext = frame_extents(np.stack(pts_i), axis)
            if obstacle_clearance(rect_from_extents(axis, *ext), obstacles) >= rho - 1e-6:
                seed = ext
                break
        if seed is None:
            raise ValueError(f"robot_start {robot.tolist()} cannot share an obstacle-free "
                             f"rectangle (clearance >= {rho:.3f} m) with the first path segment "
                             f"{way[0].tolist()} -> {way[1].round(3).tolist()}; place the robot "
                             f"behind the box, in line with the path, away from obstacles")
        corridors.append(rect_from_extents(axis, *_grow(axis, seed, obstacles, rho, bounds, cfg)))
    return Plan(corridors=np.stack(corridors), local_goals=way[1:].copy(), waypoints=way,
                footprint_radius=rho, grid_path=grid_path)


def check_corridors(corridors, local_goals, obstacles, robot_start, box_start, goal,
                    rho: float, tol: float = 1e-6) -> list[str]:
    """Every problem of a corridor chain as a sentence (empty list: valid). Checks: CCW convex
    rectangles, obstacle clearance >= rho, robot and box start in the first corridor, each local
    goal in its corridor and the next (connected chain), last local goal = goal."""
    C = np.asarray(corridors, dtype=np.float64).reshape(-1, 4, 2)
    G = np.asarray(local_goals, dtype=np.float64).reshape(-1, 2)
    problems = []
    if len(G) != len(C):
        return [f"{len(C)} corridors but {len(G)} local goals"]
    for i, c in enumerate(C):
        if not is_ccw_convex(c):
            problems.append(f"corridor {i} is not a counter-clockwise convex quadrilateral")
        clear = obstacle_clearance(c, obstacles)
        if clear < rho - tol:
            problems.append(f"corridor {i} is {clear:.3f} m from an obstacle (< rho {rho:.3f} m)")
        if not points_inside(G[i], c, tol):
            problems.append(f"local goal {i} is outside corridor {i}")
        if i + 1 < len(C) and not points_inside(G[i], C[i + 1], tol):
            problems.append(f"local goal {i} is outside corridor {i + 1} (chain not connected)")
    if not points_inside(np.asarray(robot_start, float)[:2], C[0], tol):
        problems.append("robot start is outside the first corridor")
    if not points_inside(np.asarray(box_start, float), C[0], tol):
        problems.append("box start is outside the first corridor")
    if np.linalg.norm(G[-1] - np.asarray(goal, float)) > tol:
        problems.append("the last local goal is not the final goal")
    return problems
