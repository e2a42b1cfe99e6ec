"""The graph checks on CPU, tiny: bench/update_bench.py and bench/graph_train_check.py (the
update and the toy training, eager against the static-step learner), and bench/replay_check.py
(the replay check, the lockstep check and the Sim's echo pass on a faithful env and fail where a
replay goes stale or the Sim applies stale actions)."""

import json

import pytest
from bench_module import load_bench


def test_update_bench_cpu(tmp_path, monkeypatch):
    """bench/update_bench.py (torch only) on CPU at 8 envs: both updates timed, the replay check
    passes where the two learners start alike and fails where their weights differ, and bad
    arguments are refused by name."""
    mod = load_bench("update_bench")
    assert mod.main(["--device", "cpu", "--envs", "8", "--updates", "1",
                     "--out", str(tmp_path)]) == 0
    r = json.loads((tmp_path / "update_bench.json").read_text())
    assert r["envs"] == 8 and r["samples"] == 8 * 24 and r["minibatch_steps"] == 20
    for mode in ("eager", "graph"):
        m = r["modes"][mode]
        assert m["update_s"] > 0 and m["fill_s"] > 0 and m["skipped_updates"] == 0
        assert m["graphed"] is False and "sync_sites" not in m     # CUDA only
    assert r["replay_check"]["passed"] and r["replay_check"]["max_rel_param_diff"] < 1e-6
    assert "| update [ms]" in (tmp_path / "update_bench.md").read_text()
    build = mod.build                              # a learner of other weights must fail it
    monkeypatch.setattr(mod, "build", lambda *a, seed=0: build(*a, seed=seed + a[-1]))
    cfg, dims, thr = mod.spec()
    bad = mod.replay_check(cfg, dims, thr, 8, mod.torch.device("cpu"))
    assert not bad["passed"] and bad["max_rel_param_diff"] > 1e-3
    with pytest.raises(SystemExit, match="--envs 1"):
        mod.main(["--device", "cpu", "--envs", "1"])


def test_graph_train_check_cpu(tmp_path, monkeypatch):
    """bench/graph_train_check.py on CPU (toy task, 8 envs, 2 + 1 iterations through a
    checkpoint): the two runs' records agree, as does the eager control run, and a run of another
    seed fails the check."""
    mod = load_bench("graph_train_check")
    assert mod.main(["--device", "cpu", "--envs", "8", "--iterations", "2",
                     "--resume-iterations", "1", "--out", str(tmp_path)]) == 0
    r = json.loads((tmp_path / "graph_train_check.json").read_text())
    assert r["check"]["passed"] and r["check"]["max_rel_param_diff"] == 0.0
    assert r["control"]["passed"] and r["control"]["max_rel_param_diff"] == 0.0
    assert sorted(r["modes"]) == ["eager", "eager_again", "graph"]
    for m in r["modes"].values():
        assert len(m["history"]) == 3 and m["update_s"] > 0 and m["skipped_updates"] == 0
    cpu = mod.torch.device("cpu")
    a = mod.train(8, cpu, False, 2, 0, str(tmp_path))
    monkeypatch.setattr(mod, "SEED", 2)
    b = mod.train(8, cpu, True, 2, 0, str(tmp_path))
    assert not mod.compare(a, b)["passed"]
    with pytest.raises(SystemExit, match="--resume-iterations -1"):
        mod.main(["--device", "cpu", "--resume-iterations", "-1"])


def test_replay_check_cpu(tmp_path, monkeypatch, capsys):
    """bench/replay_check.py on CPU (4 envs, iterations of 4 steps): the eager and the graphed
    modes choose the first learner's actions to the bit through a checkpoint and a new runner;
    a replay handed out one step late (a stale read) fails the check at its first stale step."""
    mod = load_bench("replay_check")
    argv = ["--device", "cpu", "--envs", "4", "--set", "train.num_steps_per_env=4", "--set",
            "sim.terrain.kind=flat"]
    assert mod.main(argv + ["--iterations", "2", "--resume-at", "1", "--modes", "eager",
                            "collect", "--lockstep", "4", "--resume-every", "2",
                            "--save-interval", "1", "--out", str(tmp_path)]) == 0
    r = json.loads((tmp_path / "replay_check.json").read_text())
    assert r["sanity"]["sane"] and sorted(r["modes"]) == ["collect", "eager"]
    assert r["resume_at"] == 1
    for m in r["modes"].values():
        assert m["passed"] and m["gap"] == m["control_gap"] == m["echo_gap"] == [0.0, 0.0]
        assert m["first_gap_over_tol"] is None
        assert m["max_network_output_diff"] == 0.0
        ls = m["lockstep"]          # two chunks of two iterations, new runners between them
        assert ls["passed"] and ls["gap"] == ls["echo_gap"] == [0.0] * 4 and ls["resumes"] == 1
        assert ls["iterations"] == 4 and not ls["stopped"]
        # both wrote a checkpoint every iteration into their run folders, as a training does
        assert ls["save_interval"] == 1 and ls["checkpoints_written"] == {"first": 4,
                                                                          "replayed": 4}
    assert "In lockstep" in (tmp_path / "replay_check.md").read_text()
    assert "lockstep: 4/4 iterations, largest gap 0.0e+00" in capsys.readouterr().out
    from corridorpush.learn import replay
    step = replay.Replay.step

    def late(self, actions):
        step(self, actions)
        return replay.clone(self._rec.outputs[max(len(self.actions) - 2, 0)])
    monkeypatch.setattr(replay.Replay, "step", late)
    assert mod.main(argv + ["--iterations", "1", "--modes", "eager", "--out",
                            str(tmp_path / "late")]) == 0
    m = json.loads((tmp_path / "late" / "replay_check.json").read_text())["modes"]["eager"]
    assert not m["passed"] and m["gap"][0] > 1e-3
    assert m["first_gap_over_tol"] == {"iteration": 1, "step": 2}   # the first stale observation
    # stale from the second step of iteration 3 (the second chunk) on: the short check (one
    # iteration) passes, the lockstep names iteration 3 and stops after its chunk
    def late_later(self, actions):
        out = step(self, actions)
        rec = self._rec
        return replay.clone(rec.outputs[self.steps - rec.dropped - 2]) if self.steps >= 10 \
            else out
    monkeypatch.setattr(replay.Replay, "step", late_later)
    assert mod.main(argv + ["--iterations", "1", "--modes", "eager", "--lockstep", "6",
                            "--out", str(tmp_path / "later")]) == 0
    m = json.loads((tmp_path / "later" / "replay_check.json").read_text())["modes"]["eager"]
    assert m["replay_passed"] and not m["passed"]
    ls = m["lockstep"]
    assert ls["first_iteration_over_tol"] == 3 and ls["gap"][:2] == [0.0, 0.0]
    assert ls["iterations"] == 4 and ls["stopped"] and not ls["passed"]
    assert ls["save_interval"] == 50 and ls["checkpoints_written"] == {"first": 0,
                                                                       "replayed": 0}
    # the Sim applies the action of the step before (a stale read of its action buffer): the
    # replayed learner still agrees (it sees the same outputs), the Sim's echo does not
    monkeypatch.setattr(replay.Replay, "step", step)
    rec_step = replay.Recorder.step

    def stale_sim(self, actions):
        prev = getattr(self, "_prev", actions)
        self._prev = replay.clone(actions)
        self.actions.append(replay.clone(actions))
        out = self.env.step(prev)
        self.outputs.append(replay.clone(out))
        return out
    monkeypatch.setattr(replay.Recorder, "step", stale_sim)
    assert mod.main(argv + ["--iterations", "1", "--modes", "eager", "--lockstep", "2",
                            "--out", str(tmp_path / "stale")]) == 0
    m = json.loads((tmp_path / "stale" / "replay_check.json").read_text())["modes"]["eager"]
    assert m["gap"] == [0.0] and m["echo_gap"][0] > 1e-3 and not m["replay_passed"]
    assert m["lockstep"]["gap"][0] == 0.0 and m["lockstep"]["max_echo_gap"] > 1e-3
    assert m["lockstep"]["first_iteration_over_tol"] == 1 and not m["passed"]
    monkeypatch.setattr(replay.Recorder, "step", rec_step)
    with pytest.raises(SystemExit, match="--save-interval -1: allowed >= 0"):
        mod.main(["--device", "cpu", "--lockstep", "2", "--save-interval", "-1"])
    with pytest.raises(SystemExit, match="--tol 0.0"):
        mod.main(["--device", "cpu", "--tol", "0"])
    with pytest.raises(SystemExit, match="--resume-every 3: allowed a multiple of --chunk 2"):
        mod.main(["--device", "cpu", "--lockstep", "6", "--resume-every", "3"])
    with pytest.raises(SystemExit, match=r"--resume-at 4: allowed range \[1, 3\]"):
        mod.main(["--device", "cpu", "--iterations", "4", "--resume-at", "4"])


def test_sim_action_echo_cpu():
    """replay.sim_action_echo on the CPU Sim: 0 to the bit for the actions the Sim applied, the
    gap for another step's actions, and envs reset in the step left out."""
    import torch

    import corridorpush as cp
    from corridorpush.config import SimConfig
    from corridorpush.learn.replay import sim_action_echo
    cfg = SimConfig()
    cfg.terrain.kind = "flat"
    sim = cp.Sim(cfg, num_envs=3, device="cpu", seed=0, validate_actions=False)
    sim.reset()
    g = torch.Generator().manual_seed(0)
    prev = torch.zeros(3, 12)
    for _ in range(3):
        a = torch.randn(3, 12, generator=g)
        out = sim.step(a)
        assert float(sim_action_echo(a, out)) == 0.0
        stale = float(sim_action_echo(prev, out))
        assert stale == pytest.approx(float((a - prev).abs().max()))
        prev = a
    out.done[:] = True                     # every env reset in the step: nothing to compare
    assert float(sim_action_echo(prev + 1.0, out)) == 0.0
