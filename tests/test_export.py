"""corridorpush/deploy/export.py: round trip, the contract's contents, and load-time mismatch
checks (dims, joint order, policy file vs contract)."""

import dataclasses
import json

import numpy as np
import pytest
import torch

from corridorpush.config import ACTOR_TERMS, SimConfig, TrainConfig
from corridorpush.deploy import export
from corridorpush.deploy.cli import main as cli_main
from corridorpush.learn.modules import MLP, ActorCritic, EmpiricalNormalization, InferencePolicy
from corridorpush.robots import JOINT_NAMES, SDK_JOINT_NAMES

TOL = 1e-5
"""Absolute tolerance between the in-memory actor and the exported graphs (float32)."""


def _modules(obs_dim=690, seed=0):
    """A fresh ActorCritic and a normaliser with non-trivial statistics (mean ~1, std ~3)."""
    torch.manual_seed(seed)
    ac = ActorCritic(obs_dim, 138, 12)
    norm = EmpiricalNormalization(obs_dim)
    norm.update(3.0 * torch.randn(512, obs_dim) + 1.0)
    return ac, norm


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    ac, norm = _modules()
    out = tmp_path_factory.mktemp("export")
    paths = export.export_policy(export.inference_module(ac.actor, norm), SimConfig(), out)
    return ac, norm, out, paths


def test_round_trip_every_backend(exported):
    ac, norm, out, paths = exported
    assert {p.name for p in paths.values()} == {"policy.pt2", "policy.pt", "policy.onnx",
                                                 "policy.json"}
    x = (4.0 * torch.randn(16, 690) + 0.5)
    with torch.no_grad():
        ref = ac.act_inference(norm(x)).numpy()
        raw_actor = ac.actor(x).numpy()
    # the normaliser is really inside the exported graph: without it the actions differ
    assert np.abs(raw_actor - ref).max() > 1e-2
    for backend in ("onnx", "pt2", "torchscript"):
        pol = export.load_exported(out, backend=backend)
        assert pol.backend == backend
        assert np.allclose(pol(x.numpy()), ref, atol=TOL)
        assert pol(np.zeros((1, 690), np.float32)).shape == (1, 12)    # batch 1 (traced at 2)
        assert np.allclose(pol(x[3].numpy()), ref[3], atol=TOL)     # single observation
        assert pol(x[3].numpy()).shape == (12,)
    # loading by file name picks that file's backend
    assert export.load_exported(paths["torchscript"]).backend == "torchscript"
    assert export.load_exported(paths["pt2"]).backend == "pt2"
    assert export.load_exported(paths["onnx"]).backend == "onnx"


def test_pt2_is_a_plain_torch_export_program(exported):
    """What a user without corridorpush runs: torch.export.load(...).module() and the contract
    from the file's extra files, at any batch size up to MAX_BATCH."""
    ac, norm, out, paths = exported
    extra = {f"{export.CONTRACT_KEY}.json": ""}
    program = torch.export.load(str(paths["pt2"]), extra_files=extra)
    assert json.loads(extra[f"{export.CONTRACT_KEY}.json"])["obs_dim"] == 690
    x = torch.randn(37, 690)
    with torch.no_grad():
        assert torch.allclose(program.module()(x), ac.act_inference(norm(x)), atol=TOL)


def test_pt2_batch_bound_is_a_clear_error(tmp_path, monkeypatch):
    """A batch above the program's dynamic bound (MAX_BATCH at export) is refused by name."""
    import corridorpush.deploy.export as export_module
    monkeypatch.setattr(export_module, "MAX_BATCH", 4)
    ac, norm = _modules(seed=1)
    export.export_policy(export.inference_module(ac.actor, norm), SimConfig(), tmp_path,
                         formats=("pt2",))
    pol = export.load_exported(tmp_path)
    assert pol.backend == "pt2" and pol(np.zeros((4, 690), np.float32)).shape == (4, 12)
    with pytest.raises(ValueError, match="batches of 1 to 4"):
        pol(np.zeros((5, 690), np.float32))


def test_auto_backend_without_onnxruntime(exported, monkeypatch):
    """Without ONNX Runtime the folder loads through torch.export; an export written before
    torch.export (no policy.pt2 in its contract) still loads through TorchScript."""
    import builtins
    real_import = builtins.__import__

    def no_ort(name, *a, **k):
        if name == "onnxruntime":
            raise ImportError("no onnxruntime here")
        return real_import(name, *a, **k)
    monkeypatch.setattr(builtins, "__import__", no_ort)
    out = exported[2]
    assert export.load_exported(out).backend == "pt2"
    contract = json.loads((out / "policy.json").read_text())
    assert contract["files"] == {"pt2": "policy.pt2", "torchscript": "policy.pt",
                                 "onnx": "policy.onnx"}


def test_contract_contents(exported):
    c = export.load_exported(exported[2]).contract
    assert (c.obs_dim, c.frame_dim, c.history_length, c.action_dim) == (690, 69, 10, 12)
    assert [(t["name"], t["dim"], t["scale"]) for t in c.terms] == [t[:3] for t in ACTOR_TERMS]
    # start of each term: cumulative dims 0, 3, 6, 9, 13, 16, 28, 40, 52, 53, 54, 55, 57, 59, 61
    assert [t["start"] for t in c.terms] == [0, 3, 6, 9, 13, 16, 28, 40, 52, 53, 54, 55, 57, 59, 61]
    assert c.history_order == "oldest_first" and c.joint_order == "model"
    assert c.joint_names == list(JOINT_NAMES) and c.sdk_joint_names == list(SDK_JOINT_NAMES)
    # model FL hip (0) is SDK index 3 (FR, FL, RR, RL); SDK FR hip (0) is model index 3
    assert c.sdk_to_model[0] == 3 and c.model_to_sdk[0] == 3 and c.sdk_to_model[6] == 9
    # hips (0, 3, 6, 9): 0.25 * 0.5 = 0.125; thigh and calf 0.25
    assert c.action_scales == pytest.approx([0.125, 0.25, 0.25] * 4)
    assert c.default_joint_pos == pytest.approx(list(SimConfig().default_joint_pos))
    # 1 / (0.005 s * 4) = 50 Hz; kp, kd: middle of (36, 44) and (0.9, 1.1)
    assert c.control_rate_hz == pytest.approx(50.0)
    assert (c.kp, c.kd) == pytest.approx((40.0, 1.0))
    assert c.effort_limit == pytest.approx([23.7, 23.7, 45.43] * 4)
    assert c.obs_clip == 100.0 and c.corridor_obs is True
    # joint_targets: q0 + scales * a; a = 1 on every joint -> FL hip 0.1 + 0.125
    assert c.joint_targets(np.ones(12))[0] == pytest.approx(0.225)


def test_contract_json_round_trip_and_strict_keys(tmp_path):
    c = export.contract_from_config(SimConfig())
    c.save(tmp_path / "c.json")
    assert export.PolicyContract.load(tmp_path / "c.json") == c
    d = c.to_dict()
    d["extra"] = 1
    with pytest.raises(ValueError, match="unknown keys"):
        export.PolicyContract.from_dict(d)
    d = c.to_dict()
    del d["obs_dim"]
    with pytest.raises(ValueError, match="missing keys"):
        export.PolicyContract.from_dict(d)
    # the vertex order: "push" from today's config; a contract written before the field existed
    # reads "given" (its policy saw the corridor as listed); anything else is refused
    assert c.corridor_order == "push"
    d = c.to_dict()
    del d["corridor_order"]
    assert export.PolicyContract.from_dict(d).corridor_order == "given"
    d["corridor_order"] = "sorted"
    with pytest.raises(ValueError, match="corridor_order 'sorted'; allowed: 'push', 'given'"):
        export.PolicyContract.from_dict(d).validate()
    # the corridor inset travels with the policy (0 in older contracts); out of range: refused
    assert c.corridor_inset == 0.0
    cfg = SimConfig()
    cfg.obs.corridor_inset = 0.05
    assert export.contract_from_config(cfg).corridor_inset == 0.05
    d = c.to_dict()
    del d["corridor_inset"]
    assert export.PolicyContract.from_dict(d).corridor_inset == 0.0
    d["corridor_inset"] = 0.5
    with pytest.raises(ValueError, match=r"corridor_inset = 0.5; allowed range \[0, 0.2\] m"):
        export.PolicyContract.from_dict(d).validate()


def _edit_json(folder, **changes):
    p = folder / "policy.json"
    d = json.loads(p.read_text())
    d.update(changes)
    p.write_text(json.dumps(d))


def _copy_export(src, dst):
    dst.mkdir()
    for name in ("policy.pt2", "policy.pt", "policy.onnx", "policy.json"):
        (dst / name).write_bytes((src / name).read_bytes())
    return dst


def test_mismatched_contract_fails_at_load(exported, tmp_path):
    out = exported[2]
    c = json.loads((out / "policy.json").read_text())
    # dims: obs_dim not history x frame
    f = _copy_export(out, tmp_path / "a")
    _edit_json(f, obs_dim=700)
    with pytest.raises(ValueError, match="obs_dim"):
        export.load_exported(f)
    # joint order: SDK names given as the model order
    f = _copy_export(out, tmp_path / "b")
    _edit_json(f, joint_names=list(SDK_JOINT_NAMES))
    with pytest.raises(ValueError, match="joint_names"):
        export.load_exported(f)
    # a consistent JSON for another layout (history 5) beside a policy exported for history 10
    f = _copy_export(out, tmp_path / "c")
    _edit_json(f, history_length=5, obs_dim=345)
    for backend in ("onnx", "pt2", "torchscript"):
        with pytest.raises(ValueError, match="exported with"):
            export.load_exported(f, backend=backend)
    # terms reordered
    f = _copy_export(out, tmp_path / "d")
    _edit_json(f, terms=c["terms"][::-1])
    with pytest.raises(ValueError, match="ACTOR_TERMS"):
        export.load_exported(f)
    with pytest.raises(ValueError, match="no policy contract"):
        export.load_exported(tmp_path / "nowhere")


def test_graph_dims_checked_against_contract(exported, tmp_path):
    """A policy file whose graph maps 345 inputs, carrying a (copied) 690 contract."""
    out = exported[2]
    text = (out / "policy.json").read_text()
    small = torch.jit.trace(MLP(345, (32,), 12).eval(), torch.zeros(1, 345))
    f = _copy_export(out, tmp_path / "g")
    torch.jit.save(small, str(f / "policy.pt"), _extra_files={"corridorpush_contract.json": text})
    with pytest.raises(ValueError, match="maps 345 inputs"):
        export.load_exported(f, backend="torchscript")
    program = torch.export.export(MLP(345, (32,), 12).eval(), (torch.zeros(2, 345),),
                                  dynamic_shapes=({0: torch.export.Dim("batch")},))
    torch.export.save(program, str(f / "policy.pt2"),
                      extra_files={"corridorpush_contract.json": text})
    with pytest.raises(ValueError, match="maps 345 inputs"):
        export.load_exported(f, backend="pt2")
    import onnx
    torch.onnx.export(MLP(345, (32,), 12).eval(), (torch.zeros(1, 345),), str(f / "policy.onnx"),
                      input_names=["obs"], output_names=["actions"], dynamo=False)
    m = onnx.load(str(f / "policy.onnx"))
    meta = m.metadata_props.add()
    meta.key, meta.value = "corridorpush_contract", text
    onnx.save(m, str(f / "policy.onnx"))
    with pytest.raises(ValueError, match="maps 345 inputs"):
        export.load_exported(f, backend="onnx")


def test_export_rejects_wrong_policy_and_obs(exported, tmp_path):
    with pytest.raises(ValueError, match="does not accept"):
        export.export_policy(MLP(345, (32,), 12), SimConfig(), tmp_path)
    with pytest.raises(ValueError, match=r"maps \(1, 690\) to \(1, 8\)"):
        export.export_policy(MLP(690, (32,), 8), SimConfig(), tmp_path)
    with pytest.raises(ValueError, match="formats"):
        export.export_policy(MLP(690, (32,), 12), SimConfig(), tmp_path, formats=("tflite",))
    pol = export.load_exported(exported[2])
    with pytest.raises(ValueError, match="obs must have shape"):
        pol(np.zeros(69, np.float32))
    with pytest.raises(ValueError, match="backend"):
        export.load_exported(exported[2], backend="tensorrt")


def test_noc_and_history_contract(tmp_path):
    from corridorpush.config import noc
    cfg = noc()
    cfg = dataclasses.replace(cfg, obs=dataclasses.replace(cfg.obs, history_length=4))
    pol = InferencePolicy(MLP(276, (16,), 12), EmpiricalNormalization(276)).eval()
    export.export_policy(pol, cfg, tmp_path, formats=("onnx",))
    c = export.load_exported(tmp_path).contract
    assert (c.obs_dim, c.history_length, c.corridor_obs) == (4 * 69, 4, False)
    with pytest.raises(ValueError, match="lists no torchscript"):
        export.load_exported(tmp_path, backend="torchscript")


def _fake_checkpoint(path, ac, norm, cfg):
    """A checkpoint dict in the learner's format (learn/checkpoint.py REQUIRED_KEYS)."""
    from corridorpush.learn import checkpoint as ck
    d = {k: None for k in ck.REQUIRED_KEYS}
    d.update(format=ck.FORMAT, version=ck.VERSION, iteration=7, policy=ac.state_dict(),
             actor_normalizer=norm.state_dict(),
             configs={"train": TrainConfig().to_dict(), "sim": cfg.to_dict(), "extra": {}},
             dims={"num_actor_obs": 690, "num_critic_obs": 138, "num_actions": 12,
                   "num_costs": 5})
    torch.save(d, path)


def test_export_from_checkpoint_file_and_cli(tmp_path):
    ac, norm = _modules(seed=3)
    ckpt = tmp_path / "run" / "model_7.pt"
    ckpt.parent.mkdir()
    _fake_checkpoint(ckpt, ac, norm, SimConfig())
    assert cli_main(["export", "--checkpoint", str(ckpt)]) == 0
    pol = export.load_exported(tmp_path / "run" / "export")
    assert pol.contract.source["iteration"] == 7
    x = torch.randn(4, 690)
    with torch.no_grad():
        ref = ac.act_inference(norm(x)).numpy()
    assert np.allclose(pol(x.numpy()), ref, atol=TOL)
    # --random writes a loadable export too
    assert cli_main(["export", "--random", "--out", str(tmp_path / "rnd"), "--preset", "noc",
                     "--formats", "onnx"]) == 0
    assert export.load_exported(tmp_path / "rnd").contract.corridor_obs is False
    with pytest.raises(ValueError, match="checkpoint"):
        export.export_checkpoint(tmp_path / "missing.pt", tmp_path / "x")
