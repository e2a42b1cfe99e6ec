"""Fig.-2-style pictures (matplotlib, Agg backend): obstacles, every corridor with its local goal,
robot and box paths, start and goal. One figure per mission (initial / goal / path panels, as the
paper's a-b-c) or per trial (path panel), and a summary grid of many panels.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.patches import Circle, Polygon  # noqa: E402

from .planner import obstacle_vertices, rect_from_extents  # noqa: E402

CORRIDOR_COLORS = ("tab:green", "tab:purple", "tab:cyan", "tab:olive", "tab:pink", "tab:brown",
                   "tab:gray", "tab:blue")
ROBOT_COLOR, BOX_COLOR, GOAL_COLOR = "tab:blue", "tab:orange", "tab:red"


@dataclass
class Scene:
    """What one panel shows (env-local metres)."""

    corridors: np.ndarray
    """(K, 4, 2)."""
    local_goals: np.ndarray
    """(K, 2)."""
    goal: np.ndarray
    """(2,)."""
    robot_xy: np.ndarray
    """(T, 2) robot base path, first row the start."""
    box_xy: np.ndarray
    """(T, 2) box path."""
    robot_yaw0: float = 0.0
    box_size: float = 0.4
    obstacles: np.ndarray = field(default_factory=lambda: np.zeros((0, 6)))
    seq_index: np.ndarray | None = None
    """(T,) active corridor per path row (highlights the active one in the goal panel)."""
    tolerance: float = 0.25
    dt: float = 0.02
    """Time between path rows [s]."""
    bounds: tuple | None = None
    """(xmin, xmax, ymin, ymax) axis limits; None: fit the corridors and paths."""
    title: str = ""


def trial_path(traj, i: int):
    """(robot_xy, box_xy, seq_index) of env ``i``: the start, then every step before its first
    done (later rows belong to a reset episode)."""
    done = np.nonzero(traj.done[:, i])[0]
    end = int(done[0]) if done.size else traj.steps
    r = np.concatenate([traj.base_xy0[i][None], traj.base_xy[:end, i]])
    b = np.concatenate([traj.box_xy0[i][None], traj.box_xy[:end, i]])
    s = np.concatenate([[0], traj.seq_index[:end, i]])
    return r, b, s


def _square(c, size):
    return rect_from_extents((1.0, 0.0), -size / 2, size / 2, -size / 2, size / 2) + c


def draw_scene(ax, sc: Scene, upto: int | None = None, corridors: str = "all") -> None:
    """Draw ``sc`` on ``ax``: paths up to row ``upto`` (None: all); ``corridors`` = ``all``,
    ``first`` or ``active`` (the one active at row ``upto``)."""
    T = len(sc.robot_xy)
    k = T - 1 if upto is None else max(0, min(int(upto), T - 1))
    for o in sc.obstacles:
        ax.add_patch(Polygon(obstacle_vertices(o), closed=True, fc="0.45", ec="0.2", lw=1.0,
                             zorder=2))
    act = int(sc.seq_index[k]) if sc.seq_index is not None else len(sc.corridors) - 1
    show = {"all": range(len(sc.corridors)), "first": [0], "active": [act]}[corridors]
    for j in show:
        col = CORRIDOR_COLORS[j % len(CORRIDOR_COLORS)]
        ax.add_patch(Polygon(sc.corridors[j], closed=True, fc=col, alpha=0.12, zorder=1))
        ax.add_patch(Polygon(sc.corridors[j], closed=True, fill=False, ec=col, lw=1.6, zorder=3,
                             label=f"corridor {j}"))
        ax.plot(*sc.local_goals[j], "x", color=col, ms=8, mew=2, zorder=5)
    ax.add_patch(Circle(sc.goal, sc.tolerance, fill=False, ec=GOAL_COLOR, ls="--", lw=1.0,
                        zorder=4))
    ax.plot(*sc.goal, "*", color=GOAL_COLOR, ms=14, zorder=6, label="goal")
    ax.plot(sc.robot_xy[:k + 1, 0], sc.robot_xy[:k + 1, 1], "-", color=ROBOT_COLOR, lw=1.5,
            zorder=4, label="robot path")
    ax.plot(sc.box_xy[:k + 1, 0], sc.box_xy[:k + 1, 1], "-", color=BOX_COLOR, lw=1.5, zorder=4,
            label="box path")
    # start: robot heading arrow, box footprint; current: same, filled
    r0, y0 = sc.robot_xy[0], sc.robot_yaw0
    ax.annotate("", xy=r0 + 0.35 * np.array([np.cos(y0), np.sin(y0)]), xytext=r0,
                arrowprops=dict(arrowstyle="->", color=ROBOT_COLOR, lw=2), zorder=7)
    ax.plot(*r0, "o", color=ROBOT_COLOR, ms=6, zorder=7)
    ax.add_patch(Polygon(_square(sc.box_xy[0], sc.box_size), closed=True, fill=False,
                         ec=BOX_COLOR, lw=1.5, zorder=5))
    if k > 0:
        ax.plot(*sc.robot_xy[k], "o", color=ROBOT_COLOR, ms=8, mfc="white", zorder=7)
        ax.add_patch(Polygon(_square(sc.box_xy[k], sc.box_size), closed=True, fc=BOX_COLOR,
                             alpha=0.5, zorder=5))
    if sc.bounds is not None:
        lo, hi = np.array(sc.bounds[::2]) - 0.2, np.array(sc.bounds[1::2]) + 0.2
    else:
        pts = np.concatenate([sc.corridors.reshape(-1, 2), sc.robot_xy, sc.box_xy,
                              sc.goal[None]])
        lo, hi = pts.min(axis=0) - 0.5, pts.max(axis=0) + 0.5
    ax.set_xlim(lo[0], hi[0])
    ax.set_ylim(lo[1], hi[1])
    ax.set_aspect("equal")
    ax.grid(True, lw=0.3, alpha=0.5)
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")


def _arrival_row(sc: Scene) -> int:
    d = np.linalg.norm(sc.box_xy - sc.goal, axis=1)
    hit = np.nonzero(d <= sc.tolerance)[0]
    return int(hit[0]) if hit.size else len(sc.box_xy) - 1


def plot_mission(sc: Scene, path: str | Path) -> Path:
    """Three panels like Fig. 2: initial (start, first corridor), goal (first arrival or the end,
    active corridor), path (all corridors, full paths). Writes a PNG and returns its path."""
    fig, axes = plt.subplots(1, 3, figsize=(15, 5))
    draw_scene(axes[0], sc, upto=0, corridors="first")
    axes[0].set_title("initial")
    k = _arrival_row(sc)
    draw_scene(axes[1], sc, upto=k, corridors="active")
    axes[1].set_title(f"goal (t = {k * sc.dt:.2f} s)" if k < len(sc.box_xy) - 1 else "end")
    draw_scene(axes[2], sc, corridors="all")
    axes[2].set_title("path")
    axes[2].legend(loc="best", fontsize=7)
    fig.suptitle(sc.title)
    return _save(fig, path, top=0.93)


def plot_trial(sc: Scene, path: str | Path) -> Path:
    """One path panel (all corridors, full paths)."""
    fig, ax = plt.subplots(figsize=(6, 6))
    draw_scene(ax, sc)
    ax.set_title(sc.title, fontsize=9)
    ax.legend(loc="best", fontsize=7)
    return _save(fig, path)


def plot_grid(scenes: list[Scene], path: str | Path, ncols: int = 3) -> Path:
    """Summary grid: one path panel per scene."""
    if not scenes:
        raise ValueError("plot_grid: scenes must hold at least one scene")
    ncols = max(1, min(int(ncols), len(scenes)))
    nrows = (len(scenes) + ncols - 1) // ncols
    fig, axes = plt.subplots(nrows, ncols, figsize=(4.5 * ncols, 4.5 * nrows), squeeze=False)
    for ax, sc in zip(axes.flat, scenes):
        draw_scene(ax, sc)
        ax.set_title(sc.title, fontsize=8)
    for ax in list(axes.flat)[len(scenes):]:
        ax.axis("off")
    return _save(fig, path)


def animate_topdown(sc: Scene, path: str | Path, fps: int = 25, max_frames: int = 100) -> Path:
    """A short top-down video of the path panel: an animated GIF written by Pillow (MP4 would
    need ffmpeg, which is not assumed). At most ``max_frames`` frames, evenly spaced over the
    episode. The static scene is rendered once; each frame restores it and draws only the moving
    artists (paths, robot, box, active corridor outline, clock)."""
    from PIL import Image

    fig, ax = plt.subplots(figsize=(5, 5), dpi=60)
    draw_scene(ax, sc, upto=0, corridors="all")
    stride = max(1, -(-len(sc.robot_xy) // max(1, int(max_frames))))  # ceil division
    rows = list(range(0, len(sc.robot_xy), stride))
    rows += [len(sc.robot_xy) - 1] if rows[-1] != len(sc.robot_xy) - 1 else []
    kw = dict(animated=True, zorder=8)
    (rline,) = ax.plot([], [], "-", color=ROBOT_COLOR, lw=1.5, **kw)
    (bline,) = ax.plot([], [], "-", color=BOX_COLOR, lw=1.5, **kw)
    (rdot,) = ax.plot([], [], "o", color=ROBOT_COLOR, ms=8, mfc="white", **kw)
    box = ax.add_patch(Polygon(_square(sc.box_xy[0], sc.box_size), closed=True, fc=BOX_COLOR,
                               alpha=0.6, **kw))
    active = ax.add_patch(Polygon(sc.corridors[0], closed=True, fill=False, ec="k", lw=2.5,
                                  **kw))
    clock = ax.text(0.02, 0.97, "", transform=ax.transAxes, va="top", fontsize=9, **kw)
    ax.set_title(sc.title, fontsize=8)
    fig.canvas.draw()
    background = fig.canvas.copy_from_bbox(fig.bbox)
    frames = []
    for k in rows:
        rline.set_data(sc.robot_xy[:k + 1, 0], sc.robot_xy[:k + 1, 1])
        bline.set_data(sc.box_xy[:k + 1, 0], sc.box_xy[:k + 1, 1])
        rdot.set_data([sc.robot_xy[k, 0]], [sc.robot_xy[k, 1]])
        box.set_xy(_square(sc.box_xy[k], sc.box_size))
        j = int(sc.seq_index[k]) if sc.seq_index is not None else 0
        active.set_xy(sc.corridors[min(j, len(sc.corridors) - 1)])
        clock.set_text(f"t = {k * sc.dt:.2f} s")
        fig.canvas.restore_region(background)
        for a in (active, rline, bline, box, rdot, clock):
            ax.draw_artist(a)
        frames.append(Image.fromarray(np.asarray(fig.canvas.buffer_rgba())[..., :3].copy()))
    plt.close(fig)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    frames[0].save(path, save_all=True, append_images=frames[1:], duration=int(1000 / fps),
                   loop=0)
    return path


def plot_learning_curve(progress_csv: str | Path, path: str | Path, window: int = 20,
                        title: str = "") -> Path:
    """Success and arrival of the training episodes against training minutes, from a run's
    ``progress.csv`` (columns ``wall_time``, ``Episode/arrival``, ``Episode/success``; the
    share that fell too where the run logged ``Episode/fall``), each a ``window``-iteration mean
    over the iterations in which episodes ended."""
    import csv

    if window < 1:
        raise ValueError(f"window = {window} is outside the allowed range [1, inf)")
    with open(progress_csv, newline="") as f:
        rows = list(csv.DictReader(f))
    need = ("wall_time", "Episode/arrival", "Episode/success")
    if not rows or any(k not in rows[0] for k in need):
        raise ValueError(f"{progress_csv}: needs rows with columns {', '.join(need)}")
    num = lambda r, k: float(r[k]) if r.get(k) not in (None, "") else np.nan  # noqa: E731
    minutes = np.array([num(r, "wall_time") for r in rows]) / 60.0
    fig, ax = plt.subplots(figsize=(6, 3.5))
    curves = [("Episode/arrival", "arrival (box at final goal)"),
              ("Episode/success", "success (arrival, inside throughout)")]
    if any(r.get("Episode/fall") not in (None, "") for r in rows):
        curves.append(("Episode/fall", "fell (episode ended in a fall)"))
    for key, label in curves:
        v = np.array([num(r, key) for r in rows]) * 100.0
        ok = np.isfinite(v)
        c = np.convolve(np.where(ok, v, 0.0), np.ones(window), "full")[:len(v)]
        n = np.convolve(ok.astype(float), np.ones(window), "full")[:len(v)]
        ax.plot(minutes, np.where(n > 0, c / np.maximum(n, 1), np.nan), label=label)
    ax.set_xlabel("training time [min]")
    ax.set_ylabel("share of training episodes [%]")
    ax.set_title(title or f"{len(rows)} iterations ({window}-iteration mean)", fontsize=9)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    return _save(fig, path)


def _save(fig, path, top: float = 1.0) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.tight_layout(rect=(0, 0, 1, top))
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def trial_scene(results, i: int) -> Scene:
    """The Scene of trial ``i`` of harness.EvalResults."""
    ts, traj, out = results.trials, results.trajectories, results.outcomes
    r, b, s = trial_path(traj, i)
    sl = int(ts.seq_len[i])
    t = out.first_arrival_time[i]
    tag = "success" if out.success[i] else ("arrived" if out.arrived[i] else "not arrived")
    title = (f"trial {i}: size {ts.size[i]:.1f} m, level {ts.level[i]}, {tag}"
             + (f", t = {t:.2f} s" if np.isfinite(t) else ""))
    return Scene(corridors=ts.corridors[i, :sl], local_goals=ts.local_goals[i, :sl],
                 goal=ts.goal[i], robot_xy=r, box_xy=b, robot_yaw0=float(ts.robot_pose[i, 2]),
                 box_size=float(traj.box_size0[i, 0]) if traj.box_size0 is not None else
                 float(np.mean(results.meta.get("box_size_range", (0.4, 0.4)))),
                 seq_index=s, dt=traj.dt, tolerance=results.meta["arrival_tolerance"], title=title)


def mission_scene(result, run: int = 0) -> Scene:
    """The Scene of run ``run`` of missions.MissionResult."""
    m, plan, traj, out = result.mission, result.plan, result.trajectories, result.outcomes
    r, b, s = trial_path(traj, run)
    tag = "success" if out.success[run] else ("reached" if out.arrived[run] else "not reached")
    return Scene(corridors=plan.corridors, local_goals=plan.local_goals, goal=m.goal,
                 robot_xy=r, box_xy=b, robot_yaw0=float(m.robot_pose[2]), box_size=m.box_size,
                 obstacles=m.obstacles, seq_index=s, dt=traj.dt, bounds=m.bounds,
                 tolerance=result.summary.get("arrival_tolerance", 0.25),
                 title=f"{m.name}: {tag}, {out.violation_time[run]:.2f} s outside, "
                       f"{int(out.obstacle_contact_steps[run])} contact steps")
