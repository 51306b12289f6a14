"""Real training steps on tiny generated data: every loss term falls, a killed run resumes from its
checkpoint, and two CPU processes train together under torchrun (gloo)."""

from __future__ import annotations

import csv
import json
import os
import signal
import subprocess
import sys
import time
from dataclasses import replace

import pytest
import torch
from conftest import TINY_NETWORK

from stow.config import Config, ModelConfig, load_config
from stow.model.stow import STOW
from stow.methods import ARCHITECTURES, build_network, load_network, train
from stow.train.loop import (GATE_LR_FACTOR, _optimizer, checkpoint_iteration, lr_factor, network_differences,
                             run_training)
from stow.train.losses import STOWCriterion

TINY_MODEL = TINY_NETWORK + ["loss.num_points=256", "train.size=[64,48]", "train.frames=3", "train.log_every=1"]


def _rows(path):
    with open(path) as f:
        return list(csv.DictReader(f))


def test_short_run_lowers_every_loss_term(plain_tabletop_dir, tmp_path):
    cfg = load_config(None, TINY_MODEL + [
        f"train.data={plain_tabletop_dir}", f"train.out={tmp_path}", "train.iterations=80", "train.lr=1e-3",
        "train.warmup_iters=5", "train.lr_steps=[1000]", "train.clip_grad_norm=1.0", "train.colour_jitter=0",
        "train.rotation_degrees=0", "train.checkpoint_every=1000", f"train.val_data={plain_tabletop_dir}", "train.eval_every=40",
    ])
    weights = train(cfg, progress=False)
    rows = _rows(tmp_path / "log.csv")
    assert [int(r["iteration"]) for r in rows] == list(range(1, 81))
    for term in ("class", "mask", "dice", "contrastive", "softmax", "total"):
        first = sum(float(r[term]) for r in rows[:15]) / 15
        last = sum(float(r[term]) for r in rows[-15:]) / 15
        assert last < first, f"{term}: {first:.4f} -> {last:.4f}"
    assert len(_rows(tmp_path / "val.csv")) == 2
    model = load_network(weights)
    assert model.cfg.hidden_dim == 32 and not model.training


def test_a_run_can_use_the_first_sequences_only_and_keep_weights_along_the_way(tabletop_dir, tmp_path):
    from stow.data.dataset import SequenceDataset

    assert len(SequenceDataset(tabletop_dir, 3, (64, 48), max_videos=1)) == 1
    with pytest.raises(ValueError, match="holds 2 videos, fewer than the 3 asked for"):
        SequenceDataset(tabletop_dir, 3, (64, 48), max_videos=3)
    cfg = load_config(None, TINY_MODEL + [f"train.data={tabletop_dir}", f"train.out={tmp_path}", "train.iterations=4",
                                          "train.sequences=1", "train.keep_every=2", "train.checkpoint_every=1000"])
    train(cfg, progress=False)
    assert sorted(p.name for p in (tmp_path / "weights").iterdir()) == ["0000002.safetensors", "0000004.safetensors"]
    assert load_network(tmp_path / "weights" / "0000002.safetensors").cfg.hidden_dim == 32


def test_a_run_trains_on_the_videos_of_several_folders(tabletop_dir, plain_tabletop_dir, tmp_path):
    from stow.train.loop import training_data

    both = load_config(None, TINY_MODEL + [f"train.data={tabletop_dir},{plain_tabletop_dir}"]).train
    data = training_data(both, depth=False, seed=0)
    assert data.cumulative_sizes == [2, 4] and [d.root for d in data.datasets] == [tabletop_dir, plain_tabletop_dir]
    assert [d.seed for d in data.datasets] == [0, 1]  # each folder draws its own augmentation
    spaced = training_data(replace(both, data=f" {tabletop_dir} , ,{plain_tabletop_dir}"), depth=False, seed=0)
    assert [d.root for d in spaced.datasets] == [tabletop_dir, plain_tabletop_dir]
    for folders, message in [(f"{tabletop_dir},{tabletop_dir}", "names a folder twice"), (" , ", "names no dataset folder"),
                             (None, "names no dataset folder")]:
        with pytest.raises(ValueError, match=message):
            training_data(replace(both, data=folders), depth=False, seed=0)
    with pytest.raises(ValueError, match="train.sequences keeps the first N videos of one folder"):
        training_data(replace(both, sequences=1), depth=False, seed=0)
    with pytest.raises(FileNotFoundError, match="none"):
        training_data(replace(both, data=f"{tabletop_dir},{tmp_path / 'none'}"), depth=False, seed=0)
    with pytest.raises(ValueError, match="needs text.*comma-separated"):
        load_config(None, TINY_MODEL + [f"train.data=[{tabletop_dir},{plain_tabletop_dir}]"])

    run = tmp_path / "run"
    subprocess.run([sys.executable, "-m", "stow.cli", "train", "--quiet", "--data", str(tabletop_dir), "--data", str(plain_tabletop_dir),
                    "--out", str(run), *TINY_MODEL, "train.iterations=2"], check=True, capture_output=True)
    assert len(_rows(run / "log.csv")) == 2
    assert load_config(run / "config.yaml", []).train.data == f"{tabletop_dir},{plain_tabletop_dir}"


def test_cpu_bfloat16_trains_close_to_float32_but_not_bit_for_bit(plain_tabletop_dir, tmp_path, monkeypatch):
    import stow.train.loop as loop

    monkeypatch.setattr(loop, "cpu_has_bfloat16", lambda: True)  # emulated where the CPU lacks it: slower, same maths
    first = {}
    for bfloat16 in (False, True):
        out = tmp_path / str(bfloat16)
        train(load_config(None, TINY_MODEL + [f"train.data={plain_tabletop_dir}", f"train.out={out}", "train.iterations=2",
                                              f"train.cpu_bfloat16={str(bfloat16).lower()}"]), progress=False)
        first[bfloat16] = float(_rows(out / "log.csv")[0]["total"])
    assert first[True] != first[False] and first[True] == pytest.approx(first[False], rel=0.02)


def test_run_training_refuses_an_architecture_the_config_does_not_name(tabletop_dir, tmp_path):
    cfg = load_config(None, TINY_NETWORK + ["model.architecture=vita", f"train.data={tabletop_dir}",
                                            f"train.out={tmp_path / 'run'}"])
    with pytest.raises(ValueError, match="given the stow architecture for a config of model.architecture=vita"):
        run_training(cfg, ARCHITECTURES["stow"])
    assert not (tmp_path / "run").exists()


def test_lr_schedule_warms_up_then_steps():
    cfg = load_config(None, ["train.warmup_iters=10", "train.warmup_factor=0.1", "train.lr_steps=[20,30]"]).train
    assert lr_factor(0, cfg) == pytest.approx(0.1)
    assert lr_factor(5, cfg) == pytest.approx(0.55)
    assert lr_factor(15, cfg) == 1.0 and lr_factor(25, cfg) == pytest.approx(0.1) and lr_factor(35, cfg) == pytest.approx(0.01)


def _stow_train(*args, env=None):
    return subprocess.Popen([sys.executable, "-m", "stow.cli", "train", "--quiet", *args],
                            stderr=subprocess.PIPE, env=env)


def test_killed_run_resumes_from_its_checkpoint(tabletop_dir, tmp_path):
    args = [*TINY_MODEL, f"train.data={tabletop_dir}", f"train.out={tmp_path}", "train.iterations=400",
            "train.checkpoint_every=5"]
    proc = _stow_train(*args)
    deadline = time.time() + 120
    while checkpoint_iteration(tmp_path) is None and proc.poll() is None and time.time() < deadline:
        time.sleep(0.1)
    time.sleep(0.5)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    saved = checkpoint_iteration(tmp_path)
    assert saved % 5 == 0 and saved < 400
    pointer = json.loads((tmp_path / "checkpoint.json").read_text())
    assert (tmp_path / "checkpoints" / pointer["weights"]).is_file() and (tmp_path / "checkpoints" / pointer["state"]).is_file()
    short = [a if not a.startswith("train.iterations=") else f"train.iterations={saved + 3}" for a in args]
    refused = _stow_train(*short)
    assert refused.wait() == 1 and b"--resume" in refused.stderr.read()
    resumed = _stow_train("--resume", *short)
    assert resumed.wait() == 0, resumed.stderr.read().decode()
    iterations = [int(r["iteration"]) for r in _rows(tmp_path / "log.csv")]
    assert iterations == list(range(1, saved + 4))  # rows past the checkpoint were redone, not repeated
    assert (tmp_path / "weights.safetensors").is_file()
    assert len(list((tmp_path / "checkpoints").glob("*.safetensors"))) == 1  # older checkpoints are removed


def test_network_differences_count_only_what_changes_the_network():
    plain = ModelConfig()
    assert network_differences(replace(plain, stride4_dim=plain.hidden_dim), plain) == []  # 0 means hidden_dim
    assert network_differences(replace(plain, stride4_dim=64, enc_levels=2), plain) == ["enc_levels", "stride4_dim"]
    assert network_differences(replace(plain, multi_frame_gate=True), plain) == ["multi_frame_gate"]
    assert network_differences(replace(plain, multi_frame_positions=False), plain) == ["multi_frame_positions"]
    single = replace(plain, multi_frame=False)
    assert network_differences(replace(single, multi_frame_gate=True, multi_frame_positions=False), single) == []


def test_optimizer_groups_follow_the_recipe():
    cfg = Config()
    cfg.model.pretrained = False
    model, criterion = STOW.from_config(cfg.model), STOWCriterion(cfg.loss)
    optimizer = _optimizer(model, criterion, cfg.train)
    def group_of(p):
        return next(g for g in optimizer.param_groups if any(q is p for q in g["params"]))
    assert group_of(criterion.logit_scale)["weight_decay"] == 0.0
    assert group_of(model.decoder.query_feat.weight)["weight_decay"] == 0.0
    conv = next(p for n, p in model.backbone.named_parameters() if p.ndim == 4)
    assert group_of(conv)["lr"] == cfg.train.lr * cfg.train.backbone_lr_factor and group_of(conv)["weight_decay"] == 0.05
    head = model.decoder.heads.track_embed[0].weight
    assert group_of(head)["lr"] == cfg.train.lr and group_of(head)["weight_decay"] == 0.05
    assert sum(len(g["params"]) for g in optimizer.param_groups) == len(list(model.parameters())) + 1

    cfg.model.in_channels = 4  # the first convolution's depth weights start at zero: it learns at the full rate
    model = STOW.from_config(cfg.model)
    optimizer = _optimizer(model, criterion, cfg.train)
    first, second = [p for p in model.backbone.parameters() if p.ndim == 4][:2]
    assert group_of(first)["lr"] == cfg.train.lr and group_of(second)["lr"] == cfg.train.lr * cfg.train.backbone_lr_factor

    cfg.model.multi_frame_gate = True  # the gates learn faster, in a group of their own, without weight decay
    model = STOW.from_config(cfg.model)
    optimizer = _optimizer(model, criterion, cfg.train)
    gates = [block.multi_frame.gate for block in model.decoder.blocks]
    assert all(group_of(g)["lr"] == cfg.train.lr * GATE_LR_FACTOR and group_of(g)["weight_decay"] == 0.0 for g in gates)
    assert len(group_of(gates[0])["params"]) == len(gates)


def test_two_cpu_processes_train_with_ddp(tabletop_dir, tmp_path):
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    cmd = [sys.executable, "-m", "torch.distributed.run", "--standalone", "--nproc_per_node", "2",
           "-m", "stow.cli", "train", "--quiet", *TINY_MODEL, f"train.data={tabletop_dir}", f"train.out={tmp_path}",
           "train.iterations=3"]
    result = subprocess.run(cmd, env=env, capture_output=True, timeout=240)
    assert result.returncode == 0, result.stderr.decode()[-2000:]
    assert [int(r["iteration"]) for r in _rows(tmp_path / "log.csv")] == [1, 2, 3]  # rank 0 alone logs
    assert load_network(tmp_path / "weights.safetensors").cfg.num_queries == 8


def test_a_run_can_start_from_another_architectures_encoder(tmp_path):
    from stow.train.loop import load_encoder
    from stow.weights import save_weights

    cfg = load_config(None, TINY_MODEL)
    source_model = STOW.from_config(cfg.model)
    source = save_weights(tmp_path / "stow.safetensors", source_model, cfg.model)
    vita_cfg = load_config(None, TINY_MODEL + ["model.architecture=vita"]).model
    vita = build_network(vita_cfg)
    fresh = {k: v.clone() for k, v in vita.state_dict().items()}
    load_encoder(vita, source)
    for name, value in vita.state_dict().items():
        if name.startswith(("backbone.", "pixel_decoder.")):
            assert (value == source_model.state_dict()[name]).all(), name
        else:
            assert (value == fresh[name]).all(), name  # the decoder keeps its own initialisation
    wider = build_network(load_config(None, TINY_MODEL + ["model.hidden_dim=48"]).model)
    with pytest.raises(ValueError, match="does not hold this config's encoder"):
        load_encoder(wider, source)
    rgbd = build_network(load_config(None, TINY_MODEL + ["model.in_channels=4"]).model)
    load_encoder(rgbd, source)  # RGB weights start an RGB-D network, its depth channel at zero
    first = "backbone." + rgbd.backbone.first_conv
    assert (rgbd.state_dict()[first][:, :3] == source_model.state_dict()[first]).all()
    assert (rgbd.state_dict()[first][:, 3] == 0).all()


def test_a_run_can_start_from_a_whole_network_and_counts_its_iterations(plain_tabletop_dir, tmp_path):
    """train.init_weights: fine-tuning, or a long run carried on on another machine from its last weights."""
    from stow.weights import read_metadata

    first = train(load_config(None, TINY_MODEL + [f"train.data={plain_tabletop_dir}", f"train.out={tmp_path / 'a'}",
                                                   "train.iterations=3"]), progress=False)
    start = load_network(first).state_dict()
    cfg = load_config(None, TINY_MODEL + [f"train.data={plain_tabletop_dir}", f"train.out={tmp_path / 'b'}",
                                          "train.iterations=2", "train.lr=1e-12", f"train.init_weights={first}"])
    second = train(cfg, progress=False)
    assert read_metadata(second)["trained_iterations"] == "5"  # 3 before, 2 here
    after = load_network(second).state_dict()
    moved = max(float((after[k].float() - v.float()).abs().max()) for k, v in start.items())
    assert moved < 1e-6  # every weight started from the file (the decoder too), and a tiny lr keeps it there
    for other, named in (("model.num_queries=5", "model.num_queries is 5 here but 8 there"),
                         ("model.dec_layers=1", "model.dec_layers is 1 here but 2 there")):  # tensors of fitting shapes
        with pytest.raises(ValueError, match=f"holds another network than this config's \\({named}\\)"):
            train(load_config(None, TINY_MODEL + [f"train.data={plain_tabletop_dir}", f"train.out={tmp_path / 'c'}",
                                                  other, f"train.init_weights={first}"]), progress=False)
    third = train(load_config(None, TINY_MODEL + [f"train.data={plain_tabletop_dir}", f"train.out={tmp_path / 'd'}",
                                                  "train.iterations=1", "model.dropout=0.1",
                                                  f"train.init_weights={first}"]), progress=False)
    assert read_metadata(third)["trained_iterations"] == "4"  # dropout shapes no weights: the file starts the run
    with pytest.raises(ValueError, match="set one of them"):
        load_config(None, [f"train.init_weights={first}", f"train.init_encoder={first}"])


def test_a_lighter_network_starts_from_a_trained_one_where_it_fits(plain_tabletop_dir, tmp_path, capsys):
    """train.init_transplant: a pixel decoder with fewer encoder levels and a narrower stride-4 step,
    started from a full network."""
    from stow.weights import save_weights

    full_cfg = load_config(None, TINY_MODEL).model
    full = STOW.from_config(full_cfg)
    source = save_weights(tmp_path / "full.safetensors", full, full_cfg)
    lighter = ["model.enc_levels=2", "model.stride4_dim=16"]
    cfg = load_config(None, TINY_MODEL + lighter + [f"train.data={plain_tabletop_dir}", f"train.out={tmp_path / 'run'}",
                                                    "train.iterations=1", "train.lr=1e-12",
                                                    f"train.init_transplant={source}"])
    torch.manual_seed(cfg.train.seed)  # as the run seeds its network's initialisation
    fresh = STOW.from_config(cfg.model).state_dict()
    after = load_network(train(cfg)).state_dict()
    theirs = full.state_dict()
    heads, points = full_cfg.nheads, full_cfg.enc_points
    close = (lambda a, b: float((a.float() - b.float()).abs().max()) < 1e-6)  # a tiny lr keeps the start
    started_fresh = []
    for name, value in after.items():
        saved = theirs.get(name)
        if name == "pixel_decoder.level_embed":
            expected = saved[:2]
        elif name.endswith(("attn.sampling_offsets.weight", "attn.sampling_offsets.bias")):
            expected = saved.unflatten(0, (heads, 3, points, 2))[:, :2].flatten(0, 3)
        elif name.endswith(("attn.attention_weights.weight", "attn.attention_weights.bias")):
            expected = saved.unflatten(0, (heads, 3, points))[:, :2].flatten(0, 2)
        elif saved is not None and saved.shape == value.shape:
            expected = saved
        else:
            expected = fresh[name]
            started_fresh.append(name)
        assert close(value, expected), name
    assert {n.split(".")[1] for n in started_fresh} == {"fpn", "coarse_proj", "lateral", "output", "mask_features"}
    assert "all but" in capsys.readouterr().out  # says what started fresh
    wider = load_config(None, TINY_MODEL + ["model.hidden_dim=48", f"train.data={plain_tabletop_dir}",
                                            f"train.out={tmp_path / 'wider'}", f"train.init_transplant={source}"])
    with pytest.raises(ValueError, match="changes only the pixel decoder, but"):
        train(wider, progress=False)
    with pytest.raises(ValueError, match="set one of them"):
        load_config(None, [f"train.init_transplant={source}", f"train.init_encoder={source}"])
