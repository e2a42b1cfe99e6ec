"""bench/env_steps.py on CPU Warp, tiny: the sanity check runs, every column and the stage split
are filled, and a variant is timed in the same run."""

import json
from pathlib import Path

import numpy as np
import pytest
from bench_module import load_bench

ROOT = Path(__file__).resolve().parents[1]


def _bench():
    return load_bench("env_steps")


def test_env_steps_cpu(tmp_path):
    """Through the command line as the README gives it (``corridorpush bench --device ...``)."""
    from corridorpush.cli import main
    rc = main(["bench", "--device", "cpu", "--envs", "2", "--steps", "2", "--repeats", "1",
               "--min-time-s", "0.2", "--terrain", "flat", "--split", "--out", str(tmp_path),
               "--variant", "fewiter:solver_iterations=2,solver_ls_iterations=4"])
    assert rc == 0
    data = json.loads((tmp_path / "env_steps.json").read_text())
    assert data["device"] == "cpu" and data["terrain"] == "flat"
    assert [r["variant"] for r in data["rows"]] == ["default", "fewiter"]
    for r in data["rows"]:
        assert r["sane"] and r["finite"] and r["standing_share"] >= 0.9
        for key in ("full", "full_zero", "physics"):
            assert r[key] > 0.0
        assert set(r["split_ms"]) == {"collide", "solver", "sensors", "gather", "task"}
        assert all(v > 0.0 for v in r["split_ms"].values())
        # --min-time-s lengthened the windows past --steps: about 0.2 s a timing (the first
        # timing's rate sizes them, so allow for the spread of a 2-core machine)
        assert r["steps"] > 2 and r["envs"] * r["steps"] / r["full"] > 0.1
    assert data["rows"][1]["overrides"] == ["solver_iterations=2", "solver_ls_iterations=4"]
    md = (tmp_path / "env_steps.md").read_text()
    assert "| fewiter | 2 |" in md and "at least 2 policy steps and 0.2 s a timing" in md


def test_env_steps_bad_variant():
    with pytest.raises(SystemExit, match="NAME:KEY=VALUE"):
        _bench().main(["--device", "cpu", "--envs", "2", "--variant", "nokv"])


def test_bench_command_passes_options_through(capsys):
    """``corridorpush bench`` hands every option to bench/env_steps.py, options first included
    (argparse's REMAINDER used to reject them: "unrecognized arguments: --device")."""
    from corridorpush.cli import main
    with pytest.raises(SystemExit) as exc:
        main(["bench", "--help"])
    assert exc.value.code == 0
    usage = capsys.readouterr().out
    assert usage.startswith("usage: corridorpush bench") and "--envs" in usage
    assert main(["bench", "--device", "cpu", "--envs", "0"]) == 2
    assert "num_envs = 0 is outside the allowed range" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["bench", "--device", "cpu", "--envs", "2", "--min-time-s", "-1"])
    assert "--min-time-s -1.0: allowed range [0, 600]" in capsys.readouterr().err


def test_profile_step_cpu(tmp_path):
    """bench/profile_step.py runs on CPU (no CUDA activity to time: an empty kernel table) and
    writes its report; the stage of a kernel comes from its name."""
    mod = load_bench("profile_step")
    assert mod.main(["--device", "cpu", "--envs", "2", "--steps", "1", "--terrain", "flat",
                     "--out", str(tmp_path)]) == 0
    data = json.loads((tmp_path / "profile.json").read_text())
    run = data["runs"][0]
    assert run["sanity"]["sane"] and run["graph_ms_per_step"] > 0 and run["eager_ms_per_step"] > 0
    assert "## default, 2 envs" in (tmp_path / "profile.md").read_text()
    assert mod.stage_of("narrow_phase_heightfield_kernel") == "collision"
    assert mod.stage_of("probe_terrain") == "collision" == mod.stage_of("box_terrain_vertices")
    assert mod.stage_of("solve_init_jaref") == "solver/other"
    with pytest.raises(SystemExit, match="--steps 0"):
        mod.main(["--device", "cpu", "--steps", "0"])


def test_profile_train_cpu(tmp_path):
    """bench/profile_train.py on CPU at 2 envs, warm-started from the shipped policy: the env
    steps alone, the collection and the update are timed, then with the graphed update and the
    static rollout, and the profiled iteration's top operators listed (no CUDA rows on a CPU);
    bad arguments are refused by name."""
    mod = load_bench("profile_train")
    assert mod.main(["--device", "cpu", "--envs", "2", "--iterations", "1",
                     "--checkpoint", str(ROOT / "corridorpush" / "policies" / "full.pt"),
                     "--set", "sim.corridor.curriculum=false", "--set", "train.num_steps_per_env=4",
                     "--graph-update", "--graph-collect", "--out", str(tmp_path)]) == 0
    r = json.loads((tmp_path / "profile_train.json").read_text())
    assert r["device"] == "cpu" and r["envs"] == 2 and r["steps_per_iteration"] == 4
    assert r["steps_only_s"] > 0 and r["collection_s"] > 0 and r["learn_s"] > 0
    assert r["top_ops"] and all(o["calls"] > 0 for o in r["top_ops"])
    assert r["sync_sites"] == []                   # CUDA only
    g = r["graph_update"]                          # on a CPU the static step runs eagerly
    assert "error" not in g and g["learn_s"] > 0 and g["skipped_updates"] == 0
    c = r["graph_collect"]                         # the static rollout, eager bodies here
    assert "error" not in c and c["collection_s"] > 0 and c["graph_update"] and not c["graphed"]
    md = (tmp_path / "profile_train.md").read_text()
    assert "| update |" in md and "With `train.graph_update`" in md
    assert "With `train.graph_collect`" in md
    with pytest.raises(SystemExit, match="--envs 0"):
        mod.main(["--device", "cpu", "--envs", "0"])
    with pytest.raises(ValueError, match="keys start with sim. or train."):
        mod.main(["--device", "cpu", "--envs", "2", "--set", "obs.noise=false"])


def test_protocol_probe_cpu(tmp_path):
    """bench/protocol_probe.py: one Table XI cell per protocol variant with the shipped policy
    (2 trials, 1 s episodes on CPU); bad input stops with the parameter named."""
    mod = load_bench("protocol_probe")
    assert mod.main(["--trials", "2", "--variants", "paper", "axis", "--episode-s", "1",
                     "--out", str(tmp_path)]) == 0
    rows = json.loads((tmp_path / "probe.json").read_text())
    assert [r["variant"] for r in rows] == ["paper", "axis"]
    assert rows[1]["protocol"] == {"corridor_axis": "push"}
    assert all(0.0 <= r["fall_rate"] <= 100.0 for r in rows)
    assert "| axis |" in (tmp_path / "probe.md").read_text()
    with pytest.raises(SystemExit, match="--goal-bearing"):
        mod.main(["--goal-bearing", "0"])


def test_probes_run_the_evaluation_config(tmp_path, monkeypatch):
    """protocol_probe and snapshot_curve evaluate under Table XI's config (pushes and forces
    off, mixed terrain), not the checkpoint's training config; --override reaches the config."""
    from corridorpush.evaluation import harness
    seen = []

    def fake_evaluate(policy, cfg, **kw):
        seen.append(cfg)
        raise RuntimeError("stop here")

    monkeypatch.setattr(harness, "evaluate", fake_evaluate)
    for script, argv in (("protocol_probe", ["--variants", "paper", "--override",
                                             "obs.corridor_order=given"]),
                         ("snapshot_curve", ["--snapshots", str(ROOT / "corridorpush" / "policies"
                                                                / "full.pt"),
                                             "--out", str(tmp_path)])):
        mod = load_bench(script)
        with pytest.raises(RuntimeError, match="stop here"):
            mod.main(argv)
    for cfg in seen:
        assert cfg.rand.push_velocity == (0.0, 0.0) and cfg.rand.disturbance_force == (0.0, 0.0)
        assert cfg.terrain.kind == "mixed" and cfg.solver_iterations == 10   # the checkpoint's
    assert seen[0].obs.corridor_order == "given" and seen[1].obs.corridor_order == "push"


def test_task_probe_cpu(tmp_path):
    """bench/task_probe.py: the shipped policy on straight and L-shaped training tasks (2 envs,
    1 s); the counts are bounded by the env count; bad input names the parameter."""
    mod = load_bench("task_probe")
    assert mod.main(["--envs", "2", "--episode-s", "1", "--out", str(tmp_path)]) == 0
    rows = json.loads((tmp_path / "task_probe.json").read_text())["rows"]
    assert [r["corner_fraction"] for r in rows] == [0.0, 1.0]
    assert all(0 <= r[k] <= 2 for r in rows
               for k in ("final_goal", "turned", "fell", "inside", "outside_at_turn"))
    assert all(r["inside"] <= r["final_goal"] and r["outside_at_turn"] <= r["turned"]
               for r in rows)
    assert rows[0]["turned"] == 0   # straight tasks have one corridor: nothing to turn
    with pytest.raises(SystemExit, match="--envs"):
        mod.main(["--envs", "0"])
    with pytest.raises(ValueError, match="corridor.corner_fraction"):
        mod.main(["--envs", "1", "--corner-fraction", "2", "--episode-s", "0.1"])


def test_stance_room_bench_cpu(tmp_path):
    """bench/stance_room.py: shares per push-stance bin of the saved Table XI evaluation (the
    shipped policy's, its four bins summing to 100 %) and of training resets (8 envs); with the
    full walk-round clearance no training stance lies outside its corridor; bad input names the
    parameter."""
    mod = load_bench("stance_room")
    assert mod.main(["--envs", "8", "--resets", "1", "--out", str(tmp_path)]) == 0
    rows = json.loads((tmp_path / "stance_room.json").read_text())["rows"]
    assert rows[0]["n"] == 1296 and len(rows) == 6
    for r in rows:
        assert abs(sum(r["share"]) - 100.0) < 1e-6 or r["n"] == 0
    assert rows[2]["corridors"].startswith("training, clearance_min None") and rows[2]["n"] == 8
    assert rows[2]["share"][0] == 0.0
    np.testing.assert_allclose(mod.bin_shares(np.array([-0.5, 0.0, 0.05, 0.2, 0.3, 9.0])),
                               [100 / 6, 200 / 6, 100 / 6, 200 / 6])
    with pytest.raises(SystemExit, match="--clearance-min"):
        mod.main(["--clearance-min", "x"])
    with pytest.raises(ValueError, match="corridor.walkround_clearance_min"):
        mod.main(["--envs", "1", "--clearance-min", "0.5"])


def test_lineage_curve_reads_the_saved_evaluations(tmp_path):
    """bench/lineage_curve.py: one row per shipped Full policy, all on the same 1 296 trials, the
    last at the shipped policy's clock; a hand-worked row; a missing model names the file."""
    mod = load_bench("lineage_curve")
    assert mod.main(["--out", str(tmp_path / "lineage.png")]) == 0
    assert (tmp_path / "lineage.png").stat().st_size > 10_000
    rows = mod.lineage_rows()
    meta = json.loads((ROOT / "corridorpush" / "policies" / "full.json").read_text())
    assert len(rows) == len(mod.LINEAGE) and {r["n"] for r in rows} == {1296}
    assert rows[-1]["minutes"] == meta["train_wall_s"] / 60
    assert [r["minutes"] for r in rows] == sorted(r["minutes"] for r in rows)
    from types import SimpleNamespace
    trials = SimpleNamespace(   # three trials: L1 arrives and succeeds; L2 arrives, L2 does not
        outcomes=SimpleNamespace(arrived=np.array([True, True, False]),
                                 success=np.array([True, False, False]),
                                 first_arrival_time=np.array([4.0, 6.0, np.nan])),
        cells=[{"level": 1, "n": 1, "success_rate": 100.0},
               {"level": 2, "n": 2, "success_rate": 0.0}])
    r = mod.row(trials)
    assert (r["success"], r["l1"], r["l2"], r["first"]) == (100 / 3, 100.0, 0.0, 5.0)
    assert r["arrival"] == 200 / 3
    assert "| 36 |" in mod.markdown(rows)
    with pytest.raises(ValueError, match="results_s35.json.gz: no model 'nope'"):
        mod._load(ROOT / "docs" / "sample_eval" / "results_s35.json.gz", "nope")


def test_actor_snapshot_and_snapshot_curve(tmp_path):
    """learn.checkpoint.actor_snapshot keeps what the evaluation needs (same actions, about 2 MB
    instead of 4-12); bench/snapshot_curve.py reads snapshots from a .tgz and a plain file and
    writes one row per snapshot, ordered by iteration; bad input names the parameter."""
    import tarfile

    import torch

    from corridorpush.learn.checkpoint import actor_snapshot, load_policy, pretrained_path
    src = pretrained_path("full")
    ck = torch.load(src, map_location="cpu", weights_only=False)
    snap = actor_snapshot(ck)
    torch.save(snap, tmp_path / "full_it.pt")
    assert (tmp_path / "full_it.pt").stat().st_size < 0.6 * src.stat().st_size
    assert snap["actor_only"] and not any(k.startswith("critic.") for k in snap["policy"])
    x = torch.randn(3, 690)
    assert torch.equal(load_policy(tmp_path / "full_it.pt")(x), load_policy(src)(x))
    with tarfile.open(tmp_path / "s.tgz", "w:gz") as tf:
        tf.add(tmp_path / "full_it.pt", arcname="full_it.pt")
    mod = load_bench("snapshot_curve")
    out = tmp_path / "curve"
    assert mod.main(["--snapshots", str(tmp_path / "s.tgz"), str(src), "--trials", "1",
                     "--sizes", "0.3", "--levels", "1", "--episode-s", "0.5",
                     "--out", str(out)]) == 0
    rows = json.loads((out / "curve.json").read_text())["rows"]
    assert len(rows) == 2 and all(r["iteration"] == ck["iteration"] for r in rows)
    assert all(0.0 <= r["success_rate"] <= 100.0 and r["n"] == 1 for r in rows)
    assert abs(rows[0]["minutes"] - ck["counters"]["wall_time"] / 60) < 1e-6
    assert (out / "curve.png").stat().st_size > 5000 and "| iteration |" in \
        (out / "curve.md").read_text()
    # --merge: an earlier curve joins a new one (here with no new snapshot) when it was measured
    # on the same trials, and is refused, naming --merge, when it was not
    small = ["--trials", "1", "--sizes", "0.3", "--levels", "1"]
    assert mod.main(["--merge", str(out / "curve.json"), *small, "--out", str(tmp_path / "m")]) == 0
    assert json.loads((tmp_path / "m" / "curve.json").read_text())["rows"] == rows
    for bad, why in ((["--trials", "2", "--sizes", "0.3", "--levels", "1"], "trials_per_cell"),
                     ([*small, "--seed", "1"], "seed"), (small[:2], "sizes")):
        with pytest.raises(SystemExit, match=f"--merge: .* has {why}"):
            mod.main(["--merge", str(out / "curve.json"), *bad, "--out", str(tmp_path / "m")])
    with pytest.raises(SystemExit, match="--merge: .* does not exist"):
        mod.main(["--merge", str(tmp_path / "none.json"), "--out", str(tmp_path / "m")])
    (tmp_path / "bad.json").write_text("{}")
    with pytest.raises(SystemExit, match="--merge: .* is not a curve.json"):
        mod.main(["--merge", str(tmp_path / "bad.json"), "--out", str(tmp_path / "m")])
    with pytest.raises(SystemExit, match="--snapshots, --merge or --compare"):
        mod.main(["--out", str(tmp_path / "m")])
    # --compare: other runs' curves beside this one (or alone), on the same trials only
    other = json.loads((out / "curve.json").read_text())
    other["rows"] = [dict(r, iteration=r["iteration"] + 50, minutes=r["minutes"] + 1.0,
                          success_rate=50.0) for r in other["rows"]]
    (tmp_path / "other.json").write_text(json.dumps(other))
    cmp = tmp_path / "cmp"
    assert mod.main(["--compare", f"b={tmp_path / 'other.json'}", "--merge",
                     str(out / "curve.json"), "--label", "a", *small, "--out", str(cmp)]) == 0
    md = (cmp / "compare.md").read_text()
    assert "**a**" in md and "**b**" in md and "| 50.0 |" in md
    assert (cmp / "compare.png").stat().st_size > 5000 and (cmp / "curve.json").is_file()
    alone = tmp_path / "alone"
    assert mod.main(["--compare", f"x={out / 'curve.json'}", f"y={tmp_path / 'other.json'}",
                     *small, "--out", str(alone)]) == 0
    assert (alone / "compare.png").is_file() and not (alone / "curve.json").exists()
    for bad, why in (([f"{out / 'curve.json'}"], "give LABEL="),
                     ([f"x={out / 'curve.json'}", f"x={tmp_path / 'other.json'}"], "given twice"),
                     ([f"x={tmp_path / 'none.json'}"], "--compare: .* does not exist")):
        with pytest.raises(SystemExit, match=why):
            mod.main(["--compare", *bad, *small, "--out", str(alone)])
    with pytest.raises(SystemExit, match="--compare: .* has seed"):
        mod.main(["--compare", f"x={out / 'curve.json'}", *small, "--seed", "1",
                  "--out", str(alone)])
    with pytest.raises(SystemExit, match="--label 'x' is also a --compare label"):
        mod.main(["--compare", f"x={out / 'curve.json'}", "--merge", str(out / "curve.json"),
                  "--label", "x", *small, "--out", str(alone)])
    with pytest.raises(SystemExit, match="--trials"):
        mod.main(["--snapshots", str(src), "--trials", "0", "--out", str(out)])
    with pytest.raises(SystemExit, match="--snapshots"):
        mod.main(["--snapshots", str(tmp_path / "missing.pt"), "--out", str(out)])
    with pytest.raises(ValueError, match="actor_snapshot"):
        actor_snapshot({"policy": {}})


def test_aot_cache_builds_cuda_binaries_without_a_gpu(tmp_path, monkeypatch):
    """bench/aot_cache.py: a module launched on the CPU is compiled for sm_90 under the name a
    GPU would look up (its CUDA hash), and the pack holds binaries and metadata only."""
    import tarfile

    import warp as wp
    aot = load_bench("aot_cache")
    wp.init()   # first, so that Warp's own cache set-up does not rewrite the folder set here
    monkeypatch.setattr(wp.config, "kernel_cache_dir", str(tmp_path / "cache" / wp.__version__))

    @wp.kernel(module="unique")
    def double(a: wp.array(dtype=float)):
        i = wp.tid()
        a[i] = 2.0 * a[i]

    @wp.kernel(module="unique")
    def triple(a: wp.array(dtype=float)):
        i = wp.tid()
        a[i] = 3.0 * a[i]

    a = wp.ones(3, device="cpu")
    with aot.BlockDimRecorder() as rec:
        wp.launch(double, 3, inputs=[a], device="cpu")
        wp.launch(triple, 3, inputs=[a], device="cpu", block_dim=64)   # the CPU runs it at 1
        wp.launch(triple, 3, inputs=[a], device="cpu", block_dim=1)    # a CPU-only size
    assert (wp.launch, wp.launch_tiled) == rec._orig   # restored on exit
    assert rec.gpu_variants(double.module) == []
    assert rec.gpu_variants(triple.module) == [64, 128]
    names = {double.module.name, triple.module.name}
    built, failed = aot.compile_loaded(90, use_ptx=False, names=names, recorder=rec)
    assert (built, failed) == (4, [])   # double at 256; triple at 256, 64 and 128

    def cubin(module, bd):
        cuda_id = module.get_module_identifier(bd)
        return tmp_path / "cache" / wp.__version__ / cuda_id / f"{cuda_id}.sm90.cubin"

    for module, bd in ((double.module, 256), (triple.module, 256), (triple.module, 64),
                       (triple.module, 128)):
        f = cubin(module, bd)
        assert f.is_file() and f.stat().st_size > 0, (module.name, bd)
    assert not cubin(double.module, 64).exists()
    cuda_id = double.module.get_module_identifier(double.module.options["block_dim"])
    parts = aot.pack(tmp_path / "cache", tmp_path / "pack")
    assert [q.name for q in parts] == ["warpcache.tar.xz.part00"]
    with tarfile.open(parts[0], "r:xz") as tar:
        names = tar.getnames()
    assert f"{wp.__version__}/{cuda_id}/{cuda_id}.sm90.cubin" in names
    assert f"{wp.__version__}/{cuda_id}/{cuda_id}.meta" in names
    assert not any(n.endswith((".o", ".cpp", ".cu")) for n in names)
    with pytest.raises(RuntimeError, match="nothing to pack"):
        aot.pack(tmp_path / "empty", tmp_path / "pack2")


def test_reward_landscape_follows_table_iv(tmp_path):
    """bench/reward_landscape.py reads the Sim's own reward kernels: at rest, with the goal
    straight behind the box, r10 (Pos 3) is 2 exp(-4) at the start (robot->box against box->goal)
    and 2 exp(0) at the pushing stance, r9 is 2 at both (robot, box and goal on one line), and
    the position terms pay more at the stance than at the start."""
    import math
    mod = load_bench("reward_landscape")
    assert mod.main(["--angles", "180", "90", "0", "--out", str(tmp_path)]) == 0
    res = json.loads((tmp_path / "landscape.json").read_text())
    rows = {(r["heading"], r["label"]): r for r in res["rows"]}
    assert len(res["rows"]) == 8
    for heading in ("box", "push"):
        start, stance = rows[(heading, "start")], rows[(heading, "arc 0 deg")]
        assert math.isclose(start["terms"]["r10"], 2 * math.exp(-4), rel_tol=1e-3)
        assert math.isclose(stance["terms"]["r10"], 2.0, rel_tol=1e-3)
        assert math.isclose(start["terms"]["r9"], 2.0, rel_tol=1e-3)
        assert math.isclose(stance["terms"]["r9"], 2.0, rel_tol=1e-3)
        assert all(start["terms"][k] == 0.0 for k in ("r2", "r4", "r5", "r6", "r7"))  # at rest
        assert stance["sum"] > 1.5 * start["sum"]
    # the stance lies on the far side of the box from the goal, at the arc radius
    box, goal = np.array(res["box"]), np.array(res["goal"])
    p = np.array([rows[("box", "arc 0 deg")]["x"], rows[("box", "arc 0 deg")]["y"]])
    assert np.isclose(np.linalg.norm(p - box), 0.75) and np.linalg.norm(p - goal) > 2.7
    assert "| arc 90 deg |" in (tmp_path / "landscape.md").read_text()
    with pytest.raises(ValueError, match="radius = 0.1 is outside the allowed range"):
        mod.landscape(180.0, 2.0, 0.1, 1.5, [0.0])


def _handoff_probe():
    return load_bench("handoff_probe")


def test_handoff_probe_classifies_steps_outside():
    """A step outside the active corridor is a hand-off step when robot and box are inside the
    corridor before it in the chain, an exit otherwise (and on a done step outside)."""
    from types import SimpleNamespace
    mod = _handoff_probe()
    c0 = [[0, 0], [2, 0], [2, 1], [0, 1]]
    c1 = [[1, 0], [2, 0], [2, 3], [1, 3]]
    # t0: in C0; t1: C1 active, robot in C0 only; t2: robot outside both; t3: done, its cost
    # outside; t4: after the trial
    col = lambda *v: np.array(v)[:, None]
    tr = SimpleNamespace(robot_inside=col(1, 0, 0, 1, 0).astype(bool),
                         box_inside=col(1, 1, 1, 1, 0).astype(bool),
                         robot_cost_out=col(0, 1, 1, 1, 1).astype(bool),
                         box_cost_out=col(0, 0, 0, 0, 0).astype(bool),
                         done=col(0, 0, 0, 1, 0).astype(bool), seq_index=col(0, 1, 1, 1, 1),
                         base_xy=np.array([[[0.5, 0.5]], [[0.8, 0.5]], [[0.8, 2.0]], [[0, 0]],
                                           [[0, 0]]]),
                         box_xy=np.array([[[1.0, 0.5]], [[1.5, 0.5]], [[1.5, 1.5]], [[0, 0]],
                                          [[0, 0]]]))
    counts = mod.classify_outside(tr, np.array([[c0, c1]], float))
    assert counts.tolist() == [[3, 1, 2]]
    rows = mod.summarize(np.array([[3, 1, 2], [2, 2, 0], [0, 0, 0]]), np.array([1, 1, 1], bool),
                         np.array([0, 0, 1], bool), {"all": np.ones(3, bool)})
    assert rows[0]["handoff_only"] == 1 and rows[0]["success_if_handoff_counted_pct"] == \
        pytest.approx(200 / 3)
    with pytest.raises(ValueError, match="corridors must be"):
        mod.classify_outside(tr, np.zeros((1, 4, 2)))


def test_handoff_probe_first_exits():
    """The first exit step of each trial: which body is outside the active corridor and the one
    before it, the active corridor, and the phase from the box's travel and the arrival time."""
    from types import SimpleNamespace
    mod = _handoff_probe()
    c0 = [[0, 0], [2, 0], [2, 1], [0, 1]]
    c1 = [[1, 0], [2, 0], [2, 3], [1, 3]]
    # env 0: t1 a hand-off step, t2 the robot outside both corridors (box pushed 1.1 m);
    # env 1: inside until its done step t2, whose cost has the box outside; env 2: inside
    b = lambda *v: np.array(v, bool).reshape(4, 3)
    tr = SimpleNamespace(
        dt=0.02, robot_inside=b(1, 1, 1, 0, 1, 1, 0, 1, 1, 0, 0, 1),
        box_inside=b(1, 1, 1, 1, 1, 1, 1, 1, 1, 0, 0, 1),
        robot_cost_out=b(0, 0, 0, 1, 0, 0, 1, 0, 0, 1, 0, 0),
        box_cost_out=b(0, 0, 0, 0, 0, 0, 0, 1, 0, 0, 0, 0),
        done=b(0, 0, 0, 0, 0, 0, 0, 1, 0, 0, 0, 0),
        seq_index=np.array([[0, 0, 0], [1, 0, 0], [1, 0, 0], [1, 0, 0]]),
        base_xy=np.array([[[0.5, 0.5]] * 3, [[0.8, 0.5]] * 3, [[0.8, 2.0]] * 3, [[0, 0]] * 3]),
        box_xy=np.array([[[1.0, 0.5]] * 3, [[1.5, 0.5]] * 3, [[1.5, 1.5]] * 3, [[0, 0]] * 3]),
        box_xy0=np.array([[1.0, 0.5], [1.45, 0.5], [1.0, 0.5]]))
    chain = np.array([[c0, c1]] * 3, float)
    ex = mod.first_exits(tr, chain, np.array([np.nan, np.nan, np.nan]))
    assert ex[0] == {"step": 2, "body": "robot", "corridor": 1, "phase": "pushing"}
    # the done step's own state is the next episode's: the box's travel is read a step before
    # (0.05 m, not a push)
    assert ex[1] == {"step": 2, "body": "box", "corridor": 0, "phase": "before the push"}
    assert ex[2] is None
    # arrived at 0.03 s, before the exit's step ends (0.06 s): after arrival
    ex = mod.first_exits(tr, chain, np.array([0.03, np.nan, np.nan]), moved_m=0.04)
    assert ex[0]["phase"] == "after arrival" and ex[1]["phase"] == "pushing"
    rows = mod.exit_table(ex, np.array([1, 0, 0], bool), np.ones(3, bool))
    assert [(r["phase"], r["body"], r["corridor"], r["trials"], r["arrived"], r["ids"])
            for r in rows] == [("pushing", "box", 0, 1, 0, [1]),
                               ("after arrival", "robot", 1, 1, 1, [0])]
    with pytest.raises(ValueError, match="moved_m = 0.0 is outside the allowed range"):
        mod.first_exits(tr, chain, np.zeros(3), moved_m=0.0)


def test_handoff_probe_cpu(tmp_path):
    """bench/handoff_probe.py end to end: one Table XI trial and one corner mission run of the
    shipped policy, 1 s each; bad input names the parameter."""
    mod = _handoff_probe()
    from corridorpush.learn.checkpoint import pretrained_path
    ck = str(pretrained_path("full"))
    assert mod.main(["--checkpoint", ck, "--trials", "1", "--sizes", "0.4", "--levels", "2",
                     "--missions", "corner", "--repeats", "1", "--episode-s", "1",
                     "--out", str(tmp_path)]) == 0
    rows = json.loads((tmp_path / "handoff.json").read_text())["rows"]
    assert [r["group"] for r in rows][-2:] == ["Table XI, all", "mission corner"]
    assert all(r["handoff_only"] <= r["trials"] for r in rows)
    assert "| mission corner | 1 |" in (tmp_path / "handoff.md").read_text()
    for bad, name in ((["--trials", "-1"], "--trials"), (["--repeats", "0"], "--repeats"),
                      (["--trials", "0"], "nothing to probe")):
        with pytest.raises(SystemExit, match=name):
            mod.main(["--checkpoint", ck, *bad, "--out", str(tmp_path)])
