"""corridorpush.learn.soup: weight averaging of policies of one lineage (``corridorpush soup``)."""

import copy

import pytest
import torch

from corridorpush.cli import main, run
from corridorpush.learn.checkpoint import (_policy_from, actor_snapshot, load_policy,
                                           pretrained_path, read_checkpoint)
from corridorpush.learn.soup import average_checkpoints, mixture_normalizer


@pytest.fixture(scope="module")
def full():
    return read_checkpoint(pretrained_path("full"))


def _shifted(ck: dict, delta: dict) -> dict:
    out = copy.deepcopy(ck)
    for k, d in delta.items():
        out["policy"][k] = out["policy"][k] + d
    return out


def test_soup_of_pair_is_the_midpoint_and_keeps_the_members(full, tmp_path):
    """w + d and w - d average to w (the same actions as w); the result is an actor-only file
    that load_policy reads, with the latest member's iteration and one row per member."""
    gen = torch.Generator().manual_seed(0)
    delta = {k: 0.05 * torch.randn(v.shape, generator=gen) for k, v in full["policy"].items()
             if k.startswith("actor.")}
    a = _shifted(full, delta)
    b = _shifted(full, {k: -d for k, d in delta.items()})
    b["iteration"] = full["iteration"] + 450
    soup = average_checkpoints([a, b], ["a.pt", "b.pt"])
    for k, v in soup["policy"].items():
        assert torch.allclose(v, full["policy"][k], atol=1e-6), k
    assert soup["actor_only"] and not soup["cost_critic"] and soup["critic_normalizer"] is None
    assert soup["iteration"] == full["iteration"] + 450
    assert soup["soup"] == [{"file": "a.pt", "iteration": full["iteration"]},
                            {"file": "b.pt", "iteration": full["iteration"] + 450}]
    torch.save(soup, tmp_path / "soup.pt")
    x = torch.randn(4, full["dims"]["num_actor_obs"], generator=gen)
    got, want = load_policy(tmp_path / "soup.pt")(x), load_policy(pretrained_path("full"))(x)
    assert torch.allclose(got, want, atol=1e-4)
    assert not torch.allclose(_policy_from(a, "cpu")(x), want, atol=1e-4)   # members differ


def test_mixture_normalizer_is_the_union_of_equal_samples():
    """Two normalisers of n samples each mix into the mean and variance of all 2n samples."""
    gen = torch.Generator().manual_seed(1)
    xa = torch.randn(5000, 6, generator=gen, dtype=torch.float64)
    xb = 3.0 + 2.0 * torch.randn(5000, 6, generator=gen, dtype=torch.float64)

    def stats(x):
        return {"mean": x.mean(0), "var": x.var(0, unbiased=False),
                "count": torch.tensor(float(len(x)), dtype=torch.float64)}
    mix, both = mixture_normalizer([stats(xa), stats(xb)]), stats(torch.cat([xa, xb]))
    assert torch.allclose(mix["mean"], both["mean"]) and torch.allclose(mix["var"], both["var"])
    assert float(mix["count"]) == 5000.0
    assert float((mix["var"] - 0.5 * (stats(xa)["var"] + stats(xb)["var"])).min()) > 1.0


def test_soup_with_critics_takes_them_from_the_given_file(full, tmp_path):
    """--critics-from: the critics, cost critic, critic normaliser and log_std of that file, the
    averaged actor; the CLI writes the file and says what it did."""
    snap_a = actor_snapshot(_shifted(full, {"actor.0.bias": torch.full((512,), 0.1)}))
    snap_b = actor_snapshot(_shifted(full, {"actor.0.bias": torch.full((512,), -0.1)}))
    torch.save(snap_a, tmp_path / "a.pt")
    torch.save(snap_b, tmp_path / "b.pt")
    out = tmp_path / "soup_full.pt"
    assert run(["soup", "--out", str(out), "--critics-from", str(pretrained_path("full")),
                str(tmp_path / "a.pt"), str(tmp_path / "b.pt")]) == 0
    soup = read_checkpoint(out)
    assert set(soup["policy"]) == set(full["policy"]) and not soup.get("actor_only")
    for k, v in full["policy"].items():
        assert torch.allclose(soup["policy"][k], v, atol=1e-6), k
    assert soup["cost_critic"].keys() == full["cost_critic"].keys()
    assert torch.equal(soup["critic_normalizer"]["mean"], full["critic_normalizer"]["mean"])
    assert soup["critics_iteration"] == full["iteration"] and soup["policy_only"]
    assert [r["file"] for r in soup["soup"]] == ["a.pt", "b.pt"]


def test_soup_refuses_members_of_another_shape(full, tmp_path):
    with pytest.raises(ValueError, match=r"checkpoints: 0 given; allowed range \[1, 256\]"):
        average_checkpoints([])
    other = copy.deepcopy(full)
    other["dims"] = dict(full["dims"], num_actor_obs=full["dims"]["num_actor_obs"] + 1)
    with pytest.raises(ValueError, match="checkpoints: other.pt has dims"):
        average_checkpoints([full, other], ["full.pt", "other.pt"])
    small = copy.deepcopy(full)
    small["policy"]["actor.6.weight"] = small["policy"]["actor.6.weight"][:6]
    with pytest.raises(ValueError, match="the actor of small.pt has other layers or shapes"):
        average_checkpoints([full, small], ["full.pt", "small.pt"])
    bad = _shifted(full, {"actor.2.bias": torch.full((256,), float("nan"))})
    with pytest.raises(ValueError, match="bad.pt has non-finite weights in actor.2.bias"):
        average_checkpoints([full, bad], ["full.pt", "bad.pt"])
    with pytest.raises(ValueError, match="critics_from: the checkpoint holds no critics"):
        average_checkpoints([full], critics_from=actor_snapshot(full))
    with pytest.raises(ValueError, match="names: 1 for 2 checkpoints"):
        average_checkpoints([full, full], ["x.pt"])


def test_soup_command_names_a_missing_file(tmp_path, capsys):
    assert main(["soup", "--out", str(tmp_path / "s.pt"), str(tmp_path / "none.pt")]) == 2
    assert "checkpoints = " in capsys.readouterr().err
    assert main(["soup", "--out", str(tmp_path / "s.pt"), "--critics-from",
                 str(tmp_path / "none.pt"), str(pretrained_path("full"))]) == 2
    assert "--critics-from = " in capsys.readouterr().err and not (tmp_path / "s.pt").exists()
