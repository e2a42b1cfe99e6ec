"""The policy shipped in the package: it loads on CPU, fits the Sim's contract, and the README's
main job (``corridorpush play`` with no policy argument) runs it end to end.

It is an early checkpoint (see corridorpush/policies/full.json): this file checks the plumbing, not
that it pushes the box (issue 6 adds that test with the trained policy)."""

import json
from pathlib import Path

import torch

import corridorpush
from corridorpush.cli import main
from corridorpush.learn.checkpoint import load_policy

POLICIES = Path(corridorpush.__file__).resolve().parent / "policies"


def test_shipped_policy_loads_and_fits_the_contract():
    meta = json.loads((POLICIES / "full.json").read_text())
    assert meta["iterations"] > 0 and meta["device"]
    policy = load_policy(POLICIES / "full.pt", "cpu")
    assert policy.dims["num_actor_obs"] == 690 and policy.dims["num_actions"] == 12
    with torch.no_grad():
        a = policy(torch.randn(3, 690))
    assert a.shape == (3, 12) and torch.isfinite(a).all()


def test_main_job_runs_the_shipped_policy(tmp_path):
    out = tmp_path / "demo"
    rc = main(["play", "--mission", "straight_gap", "--out", str(out), "--episode-s", "0.4"])
    assert rc == 0
    result = json.loads((out / "straight_gap_pretrained_result.json").read_text())
    assert result  # a real run's record
    png = out / "straight_gap_pretrained.png"
    assert png.exists() and png.stat().st_size > 10_000
