"""Reports: the Markdown Table XI (models as columns, Size as rows, per level) with the paper's
numbers beside ours on request, and JSON with every trial's outcome."""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path

import numpy as np

from ..config import PRESETS, SimConfig, variant_of
from .planner import edge_distances

# Table XI of the paper: metric -> level -> size -> model (None: the paper's "-")
PAPER_TABLE_XI = {
    "time_mean": {
        1: {0.3: {"full": 4.83, "noc": 5.94, "noa": 5.79},
            0.4: {"full": 4.87, "noc": 5.62, "noa": 4.03},
            0.5: {"full": 4.92, "noc": 5.67, "noa": None}},
        2: {0.3: {"full": 4.40, "noc": 5.01, "noa": 4.54},
            0.4: {"full": 4.53, "noc": 5.25, "noa": 3.82},
            0.5: {"full": 4.56, "noc": 5.30, "noa": 4.06}},
    },
    "arrival_rate": {
        1: {0.3: {"full": 93.0, "noc": 78.7, "noa": 2.31},
            0.4: {"full": 91.2, "noc": 77.8, "noa": 1.85},
            0.5: {"full": 94.0, "noc": 78.2, "noa": 0.0}},
        2: {0.3: {"full": 88.0, "noc": 68.1, "noa": 1.85},
            0.4: {"full": 85.2, "noc": 73.6, "noa": 2.31},
            0.5: {"full": 91.2, "noc": 70.8, "noa": 0.93}},
    },
    "success_rate": {
        1: {0.3: {"full": 87.0, "noc": 72.2, "noa": 0.93},
            0.4: {"full": 85.2, "noc": 76.9, "noa": 1.85},
            0.5: {"full": 90.3, "noc": 77.8, "noa": 0.0}},
        2: {0.3: {"full": 81.9, "noc": 19.0, "noa": 1.39},
            0.4: {"full": 78.7, "noc": 23.6, "noa": 1.39},
            0.5: {"full": 84.7, "noc": 37.5, "noa": 0.93}},
    },
}
METRIC_ROWS = (("time_mean", "Time (s)", 2), ("arrival_rate", "Arrival (%)", 1),
               ("success_rate", "Success (%)", 1))
EXTRA_ROWS = (("violation_time_mean", "Outside corridor (s)", 2), ("fall_rate", "Falls (%)", 1))


def paper_value(metric: str, level: int, size: float, model: str):
    """The paper's Table XI entry, or None where the paper has none (other sizes / models)."""
    by_size = PAPER_TABLE_XI.get(metric, {}).get(int(level), {})
    for s, row in by_size.items():
        if abs(s - float(size)) < 1e-6:
            return row.get(model.lower())
    return None


def _fmt(v, digits: int) -> str:
    return "-" if v is None or (isinstance(v, float) and not math.isfinite(v)) \
        else f"{v:.{digits}f}"


def _cell(cells: list[dict], size: float, level: int) -> dict | None:
    for c in cells:
        if abs(c["size"] - size) < 1e-6 and c["level"] == level:
            return c
    return None


def markdown_table(results: dict[str, list[dict]], compare_paper: bool = False,
                   extra: bool = True, title: str = "Evaluation metrics",
                   paper_models: dict[str, str | None] | None = None) -> str:
    """Table XI as Markdown. ``results``: {model name: list of cell dicts (harness cells)}.
    With ``compare_paper`` each entry reads ``ours (paper)``: the paper's model of that name
    (full / noc / noa), or ``paper_models[name]`` where given (``paper_models_of``; None: the
    paper has no such model, "-"). ``extra`` adds our corridor-violation time and fall rows."""
    if not results:
        raise ValueError("markdown_table: results must hold at least one model")
    models = list(results)
    all_cells = [c for cs in results.values() for c in cs]
    sizes = sorted({round(c["size"], 6) for c in all_cells})
    levels = sorted({int(c["level"]) for c in all_cells})
    n = sorted({int(c["n"]) for c in all_cells})
    head = ["Metric", "Size"] + [f"Level {lv} {m}" for lv in levels for m in models]
    lines = []
    if title:  # "" leaves the caption out
        lines.append(f"**{title}** ({'/'.join(map(str, n))} trials per "
                     f"cell" + ("; entries: ours (paper)" if compare_paper else "") + ")\n")
    lines += ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    rows = METRIC_ROWS + (EXTRA_ROWS if extra else ())
    for key, label, digits in rows:
        for i, s in enumerate(sizes):
            row = [label if i == 0 else "", f"{s:.1f}"]
            for lv in levels:
                for m in models:
                    c = _cell(results[m], s, lv)
                    txt = _fmt(None if c is None else c.get(key), digits)
                    if compare_paper and key in PAPER_TABLE_XI:
                        pm = (paper_models or {}).get(m, m)
                        pv = None if pm is None else paper_value(key, lv, s, pm)
                        txt += f" ({_fmt(pv, digits)})"
                    row.append(txt)
            lines.append("| " + " | ".join(row) + " |")
    return "\n".join(lines) + "\n"


ANGLE_BINS = (0.0, 45.0, 90.0, 135.0, 180.0)
"""Edges [deg] of the goal-angle breakdown (``angle_table``)."""


def goal_angles(trials) -> np.ndarray:
    """(N,) angle [deg, 0-180] between the robot->box and the box->goal directions of each trial
    (protocol.TrialSet): 0 = goal straight ahead of the push, 180 = goal behind the box, so that
    the robot must walk round it."""
    u = np.asarray(trials.box_pos, float) - np.asarray(trials.robot_pose, float)[:, :2]
    v = np.asarray(trials.goal, float) - np.asarray(trials.box_pos, float)
    cos = np.sum(u * v, axis=1) / np.maximum(np.linalg.norm(u, axis=1)
                                             * np.linalg.norm(v, axis=1), 1e-12)
    return np.degrees(np.arccos(np.clip(cos, -1.0, 1.0)))


DISTANCE_BINS = (1.0, 2.0, 3.0, 4.0)
"""Edges [m] of the box->goal distance breakdown (Table XI draws U[1, 4] m)."""
BOX_SIZE_BINS = (0.2, 1 / 3, 7 / 15, 0.6)
"""Edges [m] of the box-size breakdown: thirds of Table VIII's 0.2-0.6 m."""


def goal_distances(trials) -> np.ndarray:
    """(N,) planar box->goal distance [m] of each trial (protocol.TrialSet) at its start."""
    v = np.asarray(trials.goal, float) - np.asarray(trials.box_pos, float)
    return np.linalg.norm(v, axis=1)


def bin_mask(values, edges, k: int) -> np.ndarray:
    """(N,) bool: ``values`` in bin ``k`` of the rising ``edges`` (half-open, the last bin holds
    its upper edge)."""
    a, lo, hi = np.asarray(values, float), edges[k], edges[k + 1]
    return (a >= lo) & ((a < hi) | ((k == len(edges) - 2) & (a <= hi)))


def bin_label(lo: float, hi: float, digits: int) -> str:
    """A bin's row head: ``lo-hi``, ``< hi`` (lo = -inf) or ``>= lo`` (hi = inf)."""
    if not np.isfinite(lo):
        return f"< {hi:.{digits}f}"
    if not np.isfinite(hi):
        return f">= {lo:.{digits}f}"
    return f"{lo:.{digits}f}-{hi:.{digits}f}"


def breakdown_table(models: dict, values: dict, bins, title: str, column: str,
                    digits: int = 0, note: str = "") -> str:
    """Markdown: arrival, success and mean first-arrival time of every model in bins of a per-trial
    quantity, all cells pooled. ``models``: {name: harness.EvalResults}; ``values``: {name: (N,)
    the quantity of that model's trials}; ``bins``: rising edges (the last bin holds its upper
    edge; the first may be -inf and the last inf: open bins); ``title``: what the head names
    ("**By <title>**"), ``note`` before "all cells" in its brackets; ``column``: the first
    column's head, e.g. "Angle (deg)"; ``digits``: of the bin edges."""
    edges = np.asarray(bins, float)
    if edges.ndim != 1 or len(edges) < 2 or np.any(np.diff(edges) <= 0):
        raise ValueError(f"breakdown_table: bins = {list(bins)} must be at least two rising edges")
    lines = [f"**By {title}** ({note}all cells; entries: arrival % / success % / first arrival "
             "s, trials)\n", f"| {column} | " + " | ".join(models) + " |",
             "|" + "---|" * (len(models) + 1)]
    for k, (lo, hi) in enumerate(zip(edges[:-1], edges[1:])):
        row = [bin_label(lo, hi, digits)]
        for name, res in models.items():
            o = res.outcomes
            m = bin_mask(values[name], edges, k)
            if not m.any():
                row.append("-")
                continue
            arr = np.asarray(o.arrived, bool)[m]
            t = np.asarray(o.first_arrival_time, float)[m][arr]
            row.append(f"{100 * arr.mean():.1f} / {100 * np.asarray(o.success, bool)[m].mean():.1f}"
                       f" / {_fmt(float(t.mean()) if len(t) else None, 2)} ({int(m.sum())})")
        lines.append("| " + " | ".join(row) + " |")
    return "\n".join(lines) + "\n"


def angle_table(models: dict, bins=ANGLE_BINS) -> str:
    """Markdown: arrival, success and mean first-arrival time of every model by goal angle
    (``goal_angles``), all cells pooled; ``models``: {name: harness.EvalResults}."""
    edges = np.asarray(bins, float)
    if edges.ndim != 1 or len(edges) < 2 or np.any(np.diff(edges) <= 0) or edges[0] < 0 \
            or edges[-1] > 180:
        raise ValueError(f"angle_table: bins = {list(bins)} must rise within [0, 180] deg")
    return breakdown_table(models, {k: goal_angles(r.trials) for k, r in models.items()}, bins,
                           "goal angle", "Angle (deg)",
                           note="robot->box vs box->goal direction, ")


def distance_table(models: dict, bins=DISTANCE_BINS) -> str:
    """``breakdown_table`` by the box->goal distance (``goal_distances``) [m]."""
    return breakdown_table(models, {k: goal_distances(r.trials) for k, r in models.items()},
                           bins, "goal distance", "Box->goal (m)", 1)


def box_size_table(models: dict, bins=BOX_SIZE_BINS) -> str | None:
    """``breakdown_table`` by the box's edge length [m] (the first of its three sizes); None when
    a model's results hold no box sizes."""
    sizes = {}
    for k, r in models.items():
        b = getattr(r.trajectories, "box_size0", None)
        if b is None:
            return None
        b = np.asarray(b, float)
        sizes[k] = b.reshape(b.shape[0], -1)[:, 0]
    return breakdown_table(models, sizes, bins, "box size", "Box edge (m)", 2)


STANCE_OFFSET = 0.15
"""Distance [m] from the box's rear face back to the robot's base while it pushes, measured on
the shipped policy (CPU, session 33; base to box centre less half the box edge while the box
moves at 0.3-2 m/s): medians 0.09, 0.13 and 0.17 m for box edges of 0.2-0.33, 0.33-0.47 and
0.47-0.6 m (48 Table XI trials, Size 0.5, Level 1, seed 1), 0.15 m for the 0.6 m cube of the
dogleg mission. The Go2 pushes with its chest and front legs, its head over the box."""
STANCE_BINS = (-math.inf, 0.0, 0.1, 0.3, math.inf)
"""Edges [m] of the push-stance room breakdown (``stance_table``): the stance outside C0, within
0.1 m of its edge, tight, roomy."""


def stance_room(trials, box_size, offset: float = STANCE_OFFSET) -> np.ndarray:
    """(N,) signed depth [m] inside the first corridor C0 of each trial's pushing stance, the
    point ``box - (h + offset) unit(g0 - box)`` where the robot's base stands to push the box
    straight at C0's local goal g0 (h: half the box's larger planar edge): -max_i d_i over C0's
    edges, positive inside. Negative: the robot cannot push the box straight at g0 without
    leaving C0 (it must push at a slant first, or leave). ``trials``: box_pos (N, 2),
    corridors (N, S, 4, 2) CCW, local_goals (N, S, 2); ``box_size``: (N, 3) edge lengths."""
    p = stance_point(trials.box_pos, np.asarray(trials.local_goals, float)[:, 0], box_size,
                     offset)
    return -edge_distances(p, np.asarray(trials.corridors, float)[:, 0]).max(axis=-1)


def stance_point(box_pos, goal, box_size, offset: float = STANCE_OFFSET) -> np.ndarray:
    """(N, 2) [m]: where the robot's base stands to push each box straight at ``goal`` (N, 2),
    ``box - (h + offset) unit(goal - box)`` (h: half the box's larger planar edge of
    ``box_size`` (N, 3))."""
    box = np.asarray(box_pos, float)
    half = 0.5 * np.max(np.asarray(box_size, float).reshape(len(box), -1)[:, :2], axis=1)
    u = np.asarray(goal, float) - box
    u = u / np.maximum(np.linalg.norm(u, axis=1, keepdims=True), 1e-12)
    return box - (half + float(offset))[:, None] * u


def stance_table(models: dict, bins=STANCE_BINS) -> str | None:
    """``breakdown_table`` by ``stance_room`` [m]; None when a model's results hold no box sizes
    or no corridors."""
    rooms = {}
    for k, r in models.items():
        b = getattr(r.trajectories, "box_size0", None)
        if b is None or getattr(r.trials, "corridors", None) is None:
            return None
        rooms[k] = stance_room(r.trials, b)
    return breakdown_table(models, rooms, bins, "push-stance room", "Room (m)", 1,
                           note=f"depth in C0 of the robot's base {STANCE_OFFSET:g} m behind the "
                                "box pushing it at C0's local goal, ")


def sign_test_p(gained: int, lost: int) -> float:
    """Two-sided exact sign test: the probability, were both outcomes equally likely, of a split
    of the ``gained + lost`` discordant trials at least as uneven as this one (1 with none)."""
    if gained < 0 or lost < 0:
        raise ValueError(f"sign_test_p: gained = {gained}, lost = {lost} must be >= 0")
    n, k = gained + lost, min(gained, lost)
    if n == 0:
        return 1.0
    tail = sum(math.comb(n, i) for i in range(k + 1))      # exact integers: any n
    return min(1.0, 2 * tail / (1 << n))


def _same_trials(a, b) -> bool:
    ta, tb = a.trials, b.trials
    return all(np.shape(getattr(ta, k)) == np.shape(getattr(tb, k))
               and np.allclose(getattr(ta, k), getattr(tb, k)) for k in
               ("robot_pose", "box_pos", "goal"))


def paired_table(models: dict) -> str | None:
    """Markdown: every model against the first on the same trials (its success and arrival, the
    first's, the trials only it succeeds in / arrives in and only the first does, and the sign
    test's p of that split: a difference in the mean is read against the trials that differ);
    None with one model, or when the models were not run on the same trials."""
    names = list(models)
    if len(names) < 2:
        return None
    ref = models[names[0]]
    if not all(_same_trials(ref, models[n]) for n in names[1:]):
        return None
    lines = [f"**Paired against {names[0]}** (the same {len(ref.outcomes.success)} trials; "
             "entries: % of them, then trials gained / lost against it, sign test p)\n",
             "| Model | Success (%) | gained / lost | p | Arrival (%) | gained / lost | p |",
             "|---|---:|---:|---:|---:|---:|---:|"]
    keys = ("success", "arrived")
    first = {k: np.asarray(getattr(ref.outcomes, k), bool) for k in keys}
    row = [names[0]]
    for key in keys:
        row += [f"{100 * first[key].mean():.1f}", "-", "-"]
    lines.append("| " + " | ".join(row) + " |")
    for name in names[1:]:
        row = [name]
        for key in keys:
            a, b = first[key], np.asarray(getattr(models[name].outcomes, key), bool)
            g, lo = int((b & ~a).sum()), int((a & ~b).sum())
            row += [f"{100 * b.mean():.1f}", f"{g} / {lo}", f"{sign_test_p(g, lo):.3g}"]
        lines.append("| " + " | ".join(row) + " |")
    return "\n".join(lines) + "\n"


def breakdowns(models: dict) -> str:
    """The goal-angle, box->goal distance, box-size and push-stance room breakdowns, one after
    another, then (several models on the same trials) ``paired_table``."""
    parts = [angle_table(models), distance_table(models), box_size_table(models),
             stance_table(models), paired_table(models)]
    return "\n".join(p for p in parts if p is not None)


def paper_models_of(models: dict) -> dict[str, str | None]:
    """{name: the paper's model to compare it with}: the name itself where it is full / noc /
    noa, else what the model's config is (``presets.variant_of`` of its ``meta["sim_config"]``;
    None without one, or with one that today's SimConfig no longer reads), so that
    ``--checkpoint mine=...`` of a Full run still gets the paper's Full column."""
    return {name: name.lower() if name.lower() in PRESETS else _config_variant(r)
            for name, r in models.items()}


def _config_variant(result) -> str | None:
    sim = (getattr(result, "meta", None) or {}).get("sim_config")
    if not sim:
        return None
    try:
        return variant_of(SimConfig.from_dict(sim))
    except (ValueError, TypeError, KeyError):                # a file of an older config layout
        return None


def table_text(models: dict, compare_paper: bool = False) -> str:
    """``table.md``'s text: Table XI (``markdown_table``), then ``breakdowns``; ``models``:
    {name: harness.EvalResults or a ``load_results`` entry}."""
    paper = paper_models_of(models) if compare_paper else None
    return markdown_table({k: r.cells for k, r in models.items()}, compare_paper,
                          paper_models=paper) + "\n" + breakdowns(models)


def _py(x):
    """NumPy scalars / arrays and non-finite floats to JSON-ready values."""
    if isinstance(x, dict):
        return {str(k): _py(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_py(v) for v in x]
    if isinstance(x, np.ndarray):
        return _py(x.tolist())
    if isinstance(x, np.generic):
        x = x.item()
    if isinstance(x, float) and not math.isfinite(x):
        return None
    return x


def trial_rows(res) -> list[dict]:
    """Every trial of a harness.EvalResults: its setup and its outcome."""
    ts, out = res.trials, res.outcomes
    rows = []
    for i in range(len(ts)):
        sl = int(ts.seq_len[i])
        rows.append({"trial": i, "cell": int(ts.cell[i]), "size": float(ts.size[i]),
                     "level": int(ts.level[i]), "robot_pose": ts.robot_pose[i],
                     "box_pos": ts.box_pos[i], "goal": ts.goal[i],
                     "goal_inside": bool(ts.goal_inside[i]), "seq_len": sl,
                     "corridors": ts.corridors[i, :sl], "local_goals": ts.local_goals[i, :sl],
                     "box_size": None if res.trajectories.box_size0 is None else
                     res.trajectories.box_size0[i], **out.row(i)})
    return _py(rows)


def results_json(models: dict, extra_meta: dict | None = None) -> dict:
    """{"meta", "models": {name: {"meta", "cells", "trials"}}} for harness results by model."""
    return _py({"meta": extra_meta or {},
                "models": {name: {"meta": r.meta, "cells": r.cells, "trials": trial_rows(r)}
                           for name, r in models.items()}})


def load_results(path: str | Path) -> dict:
    """The models of a ``results.json`` (``.json.gz``, or the ``evaluate --out`` folder holding
    it) as {name: namespace} with ``cells``, ``meta``, ``trials`` (robot_pose (N, 3), box_pos and
    goal (N, 2) [m]), ``outcomes`` (arrived, success, first_arrival_time [s], NaN where not
    arrived; final_dist [m], box to goal at the end, or None in files without it) and
    ``trajectories.box_size0`` ((N, 3) [m] or None): a saved evaluation, tabulated again."""
    import gzip
    from types import SimpleNamespace

    path = Path(path)
    path = path / "results.json" if path.is_dir() else path     # the folder evaluate wrote
    if not path.is_file():
        raise ValueError(f"results = {str(path)!r}: no such file (a results.json or .json.gz "
                         "that `corridorpush evaluate` wrote, or the folder holding it)")
    opener = gzip.open if path.suffix == ".gz" else open
    try:
        with opener(path, "rt") as f:
            data = json.load(f)
        models = data["models"]
    except (OSError, ValueError, KeyError, TypeError) as e:
        raise ValueError(f"results = {str(path)!r}: not a results file of `corridorpush "
                         f"evaluate` ({type(e).__name__}: {e})") from None
    out = {}
    for name, m in models.items():
        tr = m["trials"]

        def col(key, dtype=float):
            return np.array([t[key] for t in tr], dtype=dtype)

        fa = [np.nan if t["first_arrival_time"] is None else t["first_arrival_time"] for t in tr]
        sizes = None if any(t.get("box_size") is None for t in tr) else col("box_size")
        corridors = local_goals = None
        if all("corridors" in t and "local_goals" in t for t in tr):
            # padded to two entries as protocol.TrialSet holds them (C1 repeats C0 where unused)
            corridors = np.array([(t["corridors"] * 2)[:2] for t in tr], dtype=float)
            local_goals = np.array([(t["local_goals"] * 2)[:2] for t in tr], dtype=float)
        out[name] = SimpleNamespace(
            cells=m["cells"], meta=m.get("meta", {}),
            trials=SimpleNamespace(robot_pose=col("robot_pose"), box_pos=col("box_pos"),
                                   goal=col("goal"), corridors=corridors,
                                   local_goals=local_goals),
            outcomes=SimpleNamespace(arrived=col("arrived", bool), success=col("success", bool),
                                     first_arrival_time=np.array(fa, float),
                                     final_dist=col("final_dist") if all(
                                         "final_dist" in t for t in tr) else None),
            trajectories=SimpleNamespace(box_size0=sizes))
    return out


def write_result_files(out_dir: str | Path | None, stem: str, data,
                       markdown: str | list[str] | None = None) -> dict[str, Path]:
    """``<stem>.json`` (``data`` made JSON-ready: NumPy values as Python ones, NaN and inf as
    null) and, given ``markdown`` (text or lines), ``<stem>.md`` under ``out_dir``, made if
    missing; nothing without ``out_dir``. Returns the paths written (the benchmarks' --out)."""
    if out_dir is None:
        return {}
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths = {"json": out / f"{stem}.json"}
    paths["json"].write_text(json.dumps(_py(data), indent=1) + "\n")
    if markdown is not None:
        text = markdown if isinstance(markdown, str) else "\n".join(markdown)
        paths["md"] = out / f"{stem}.md"
        paths["md"].write_text(text.rstrip("\n") + "\n")
    return paths


def write_reports(out_dir: str | Path, models: dict, compare_paper: bool = False,
                  extra_meta: dict | None = None) -> dict[str, Path]:
    """Write ``table.md`` (``table_text``: Table XI, then the breakdowns by goal angle, box->goal
    distance and box size) and ``results.json`` under ``out_dir``; returns their paths."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    (out / "table.md").write_text(table_text(models, compare_paper))
    written = write_result_files(out, "results", results_json(models, extra_meta))
    return {"table": out / "table.md", "json": written["json"]}


def mission_table(rows: list[tuple[str, str, dict]]) -> str:
    """Markdown of mission results: rows of (mission, model, MissionResult.summary)."""
    head = ("| Mission | Model | Corridors | Reached (%) | Time (s) | Outside corridor (s) | "
            "Obstacle contact (%) | Falls |")
    lines = [head, "|" + "---|" * 8]
    for mission, model, s in rows:
        lines.append(f"| {mission} | {model} | {s['corridors']} | {_fmt(s['arrival_rate'], 1)} | "
                     f"{_fmt(s['time_mean'], 2)} | {_fmt(s['violation_time_mean'], 2)} | "
                     f"{_fmt(s['obstacle_contact_rate'], 1)} | {s['falls']} |")
    return "\n".join(lines) + "\n"


def progress_printer(label: str = "", stream=None):
    """``progress(t, total)`` for long rollouts, on stderr: on a terminal one line rewritten in
    place; in a log (not a terminal) a line at each tenth of the way, so that logs stay short.
    ``progress.finish()`` ends a terminal line left open by a rollout that stopped early."""
    stream = stream if stream is not None else sys.stderr
    tty = hasattr(stream, "isatty") and stream.isatty()
    head = f"  {label}: " if label else "  "
    shown, open_line = -1, False

    def progress(t: int, total: int) -> None:
        nonlocal shown, open_line
        if tty:
            print(f"\r{head}step {t}/{total}", end="", file=stream, flush=True)
            open_line = True
            if t >= total:
                finish()
            return
        tenth = (10 * t) // max(1, total)
        if tenth > shown and (tenth > 0 or t >= total):
            shown = tenth
            print(f"{head}step {t}/{total}", file=stream, flush=True)

    def finish() -> None:
        nonlocal open_line
        if open_line:
            print(file=stream, flush=True)
            open_line = False

    progress.finish = finish
    return progress
