"""The STOW network: deformable attention against a hand-written sampler, torchvision-compatible
backbones, RGB-D input, the multi-frame link between frames, and the encode/decode split."""

from __future__ import annotations

import math

import pytest
import torch
from safetensors.torch import save_file

from stow.config import LossConfig, ModelConfig, load_config
from stow.model import STOW, MSDeformAttn, build_backbone
from stow.model.backbone import FrozenBatchNorm2d, conv_norm, normalise_images, packaged_mobilenet_weights
from stow.model.decoder import MultiFrameAttention, attention_mask
from stow.model.msdeform_attn import ms_deform_attn_sample
from stow.train.losses import STOWCriterion

TINY = dict(pretrained=False, hidden_dim=32, num_queries=6, nheads=2, dim_feedforward=64, dec_layers=3,
            enc_layers=1, enc_points=2, mask_dim=16, track_dim=8)
PAPER = dict(backbone="resnet50", pretrained=False, hidden_dim=256, num_queries=100, nheads=8, dim_feedforward=2048,
             dec_layers=10, enc_layers=6, mask_dim=256, track_dim=256)
SHAPES = [(5, 7), (3, 4), (2, 1)]  # (H, W) per level; H != W so a swapped normaliser shows
RESNET50_WEIGHTS = 23_508_032  # torchvision resnet50 (25,557,032) without fc
MOBILENET_V2_WEIGHTS = 2_223_872  # torchvision mobilenet_v2 (3,504,872) without its classifier


def tiny(**overrides) -> STOW:
    torch.manual_seed(0)
    return STOW(ModelConfig(**{**TINY, **overrides})).eval()


def reference_sample(value, shapes, locations, weights):
    """Bilinear sampling written out corner by corner: pixel centres at (i + 0.5) / size, zero outside."""
    batch, _, heads, dh = value.shape
    queries, levels, points = locations.shape[1], locations.shape[3], locations.shape[4]
    starts = [sum(h * w for h, w in shapes[:level]) for level in range(levels)]
    out = torch.zeros(batch, queries, heads, dh, dtype=torch.float64)
    for n in range(batch):
        for q in range(queries):
            for head in range(heads):
                for level, (h, w) in enumerate(shapes):
                    for p in range(points):
                        x = float(locations[n, q, head, level, p, 0]) * w - 0.5
                        y = float(locations[n, q, head, level, p, 1]) * h - 0.5
                        x0, y0 = math.floor(x), math.floor(y)
                        for yi in (y0, y0 + 1):
                            for xi in (x0, x0 + 1):
                                if 0 <= xi < w and 0 <= yi < h:
                                    corner = (1 - abs(x - xi)) * (1 - abs(y - yi))
                                    weight = float(weights[n, q, head, level, p]) * corner
                                    out[n, q, head] += weight * value[n, starts[level] + yi * w + xi, head].double()
    return out.reshape(batch, queries, heads * dh)


def level_tensors(shapes):
    starts = torch.tensor([sum(h * w for h, w in shapes[:i]) for i in range(len(shapes))])
    return torch.tensor(shapes), starts


def test_deformable_sampling_matches_reference():
    torch.manual_seed(0)
    s = sum(h * w for h, w in SHAPES)
    value = torch.randn(2, s, 2, 4)
    locations = torch.rand(2, 5, 2, 3, 2, 2) * 1.4 - 0.2  # some points fall off the map
    weights = torch.rand(2, 5, 2, 3, 2)
    got = ms_deform_attn_sample(value, *level_tensors(SHAPES), locations, weights)
    torch.testing.assert_close(got, reference_sample(value, SHAPES, locations, weights).float(), atol=1e-5, rtol=1e-5)


def test_msdeform_attn_module_matches_reference():
    torch.manual_seed(1)
    attn = MSDeformAttn(d_model=16, n_levels=3, n_heads=2, n_points=2)
    with torch.no_grad():
        for p in attn.parameters():
            p.normal_(0, 0.3)  # offsets and weights that depend on the query
    s = sum(h * w for h, w in SHAPES)
    query, reference, value_in = torch.randn(2, 5, 16), torch.rand(2, 5, 3, 2), torch.randn(2, s, 16)
    padding = torch.rand(2, s) < 0.2
    with torch.no_grad():
        got = attn(query, reference, value_in, *level_tensors(SHAPES), padding_mask=padding)
        value = attn.value_proj(value_in).masked_fill(padding[..., None], 0.0).view(2, s, 2, 8)
        offsets = attn.sampling_offsets(query).view(2, 5, 2, 3, 2, 2)
        weights = attn.attention_weights(query).view(2, 5, 2, 6).softmax(-1).view(2, 5, 2, 3, 2)
        size_xy = torch.tensor([[w, h] for h, w in SHAPES], dtype=torch.float32)[:, None, :]
        locations = reference[:, :, None, :, None, :] + offsets / size_xy
        expected = attn.output_proj(reference_sample(value, SHAPES, locations, weights).float())
    torch.testing.assert_close(got, expected, atol=1e-5, rtol=1e-5)


def test_mobilenet_loads_torchvision_imagenet_file_strictly():
    file = torch.load(packaged_mobilenet_weights(), map_location="cpu", weights_only=True)
    expected = {k: v for k, v in file.items() if not k.startswith("classifier.") and "num_batches" not in k}
    net = build_backbone(ModelConfig(backbone="mobilenet_v2", pretrained=True)).eval()
    state = net.state_dict()
    assert state.keys() == expected.keys()
    assert all(torch.equal(state[k], v) for k, v in expected.items())
    assert sum(v.numel() for k, v in state.items() if "running" not in k) == MOBILENET_V2_WEIGHTS
    with torch.no_grad():
        outs = net(torch.rand(1, 3, 48, 64))
        odd = net(torch.rand(1, 3, 49, 65))
    assert [tuple(o.shape) for o in outs] == [(1, 24, 12, 16), (1, 32, 6, 8), (1, 96, 3, 4), (1, 1280, 2, 2)]
    assert [tuple(o.shape[-2:]) for o in odd] == [(13, 17), (7, 9), (4, 5), (2, 3)]  # ceil(size / stride)


@pytest.mark.parametrize("groups", [1, 8])
def test_folded_frozen_batch_norm_equals_conv_then_norm_in_value_and_gradient(groups):
    torch.manual_seed(0)
    conv = torch.nn.Conv2d(8, 16 if groups == 1 else 8, 3, 2, 1, groups=groups, bias=False)
    norm = FrozenBatchNorm2d(conv.out_channels)
    for name in ("weight", "bias", "running_mean"):
        getattr(norm, name).normal_()
    norm.running_var.uniform_(0.5, 2.0)
    x = torch.randn(2, 8, 9, 11)
    folded = conv_norm(conv, norm, x)
    (grad_folded,) = torch.autograd.grad(folded.square().sum(), conv.weight)
    plain = norm(conv(x))
    (grad_plain,) = torch.autograd.grad(plain.square().sum(), conv.weight)
    assert torch.allclose(folded, plain, atol=1e-5) and torch.allclose(grad_folded, grad_plain, rtol=1e-4, atol=1e-4)


def test_normalisation_is_imagenet_on_rgb_and_depth_relative_to_the_frame():
    rgb = torch.tensor([0.485, 0.456, 0.406]).view(1, 3, 1, 1).expand(2, 3, 4, 5)
    depth = torch.full((2, 1, 4, 5), 1.25)
    depth[0, 0, 0, :2] = 1.15  # an object 10 cm above its table, 20 cm below the frame's mean
    depth[0, 0, 0, 2] = 0.0  # no reading
    depth[0, 0, 1, 0] = 3.0  # the far wall, beyond the clamp
    depth[1] += 0.5  # the same flat table, the camera 50 cm further back
    cfg = ModelConfig()
    out = normalise_images(torch.cat([rgb, depth], dim=1), cfg.depth_unit, cfg.depth_range)
    torch.testing.assert_close(out[:, :3], torch.zeros(2, 3, 4, 5))
    mean = (1.25 * 16 + 1.15 * 2 + 3.0) / 19
    torch.testing.assert_close(out[0, 3, 0, :3], torch.tensor([(1.15 - mean) / 0.05] * 2 + [0.0]))
    assert out[0, 3, 1, 0] == 8.0 and torch.equal(out[1, 3], torch.zeros(4, 5))
    white = normalise_images(torch.ones(1, 3, 1, 1), cfg.depth_unit, cfg.depth_range).flatten()
    torch.testing.assert_close(white, (1 - torch.tensor([0.485, 0.456, 0.406])) / torch.tensor([0.229, 0.224, 0.225]))


def test_rgbd_depth_weights_start_at_zero_and_depth_is_wired_in():
    imagenet = torch.load(packaged_mobilenet_weights(), map_location="cpu", weights_only=True)["features.0.0.weight"]
    first = build_backbone(ModelConfig(pretrained=True, in_channels=4)).features[0][0].weight
    assert first.shape == (32, 4, 3, 3)
    assert torch.equal(first[:, :3], imagenet) and not first[:, 3].any()

    model = tiny(in_channels=4)
    assert not model.backbone.features[0][0].weight[:, 3].any()
    rgb = torch.rand(1, 2, 3, 48, 64)
    near, far = torch.full((1, 2, 1, 48, 64), 0.5), torch.rand(1, 2, 1, 48, 64) * 3
    with torch.no_grad():
        a = model(torch.cat([rgb, near], dim=2))["layers"][-1]
        b = model(torch.cat([rgb, far], dim=2))["layers"][-1]
        assert a["masks"].shape == (1, 2, 6, 12, 16)
        assert torch.equal(a["logits"], b["logits"])  # depth has no say until it is trained
        model.backbone.features[0][0].weight[:, 3].normal_()
        c = model(torch.cat([rgb, far], dim=2))["layers"][-1]
    assert not torch.allclose(a["logits"], c["logits"])


def test_the_depth_encoding_travels_with_the_weights_file(tmp_path):
    """A network trained for another sensor range reads depth with its own unit after a reload."""
    from stow.methods import load_network
    from stow.weights import save_weights

    rgbd = torch.cat([torch.rand(1, 2, 3, 48, 64), 0.8 + torch.rand(1, 2, 1, 48, 64)], dim=2)
    outputs = {}
    for unit in (0.05, 0.2):
        model = tiny(in_channels=4, depth_unit=unit, depth_range=3.0)
        with torch.no_grad():
            model.backbone.features[0][0].weight[:, 3].normal_()
        path = save_weights(tmp_path / f"unit{unit}.safetensors", model, model.cfg)
        reloaded = load_network(path)
        assert (reloaded.cfg.depth_unit, reloaded.cfg.depth_range) == (unit, 3.0)
        with torch.no_grad():
            outputs[unit] = reloaded(rgbd)["layers"][-1]["logits"]
            torch.testing.assert_close(outputs[unit], model(rgbd)["layers"][-1]["logits"])
    assert not torch.allclose(outputs[0.05], outputs[0.2])


@pytest.mark.parametrize("multi_frame", [True, False])
def test_multi_frame_attention_is_the_only_link_between_frames(multi_frame):
    model = tiny(multi_frame=multi_frame)
    frames = torch.rand(1, 2, 3, 48, 64)
    changed = frames.clone()
    changed[:, 1] = torch.rand(3, 48, 64)
    with torch.no_grad():
        a, b = model(frames)["layers"], model(changed)["layers"]
    for key in ("logits", "track", "masks"):
        assert torch.equal(a[0][key][:, 0], b[0][key][:, 0])  # the learnable queries alone see no other frame
        assert not torch.equal(a[-1][key][:, 1], b[-1][key][:, 1])
        assert torch.equal(a[-1][key][:, 0], b[-1][key][:, 0]) != multi_frame


def test_gated_multi_frame_attention_starts_as_no_link_and_learns_to_open():
    model = tiny(multi_frame_gate=True)
    frames = torch.rand(1, 2, 3, 48, 64)
    changed = frames.clone()
    changed[:, 1] = torch.rand(3, 48, 64)
    gates = [block.multi_frame.gate for block in model.decoder.blocks]
    with torch.no_grad():
        assert all(float(g) == 0.0 for g in gates)
        closed = model(frames)["layers"][-1], model(changed)["layers"][-1]
        for g in gates:
            g.fill_(0.5)
        opened = model(frames)["layers"][-1], model(changed)["layers"][-1]
    single = tiny(multi_frame=False)  # the same network without the layer: what a closed gate must be
    single.load_state_dict({k: v for k, v in model.state_dict().items() if ".multi_frame." not in k})
    with torch.no_grad():
        alone = single(frames)["layers"][-1]
    assert all(block.multi_frame.norm is None for block in model.decoder.blocks)  # no post-norm to change the queries
    for key in ("logits", "track", "masks"):
        assert torch.equal(closed[0][key][:, 0], closed[1][key][:, 0])  # frame 0 does not see frame 1 yet
        assert not torch.equal(opened[0][key][:, 0], opened[1][key][:, 0])
        torch.testing.assert_close(closed[0][key], alone[key])
    with torch.no_grad():
        for g in gates:
            g.zero_()
    layers = model.train()(frames)["layers"]
    sum(layer["track"].sum() + layer["masks"].sum() for layer in layers[1:]).backward()
    assert all(g.grad is not None and float(g.grad.abs()) > 0 for g in gates)  # a closed gate still learns


@pytest.mark.parametrize("positions", [True, False])
def test_multi_frame_attention_without_positions_is_the_papers_equation(positions):
    torch.manual_seed(0)
    layer = MultiFrameAttention(16, 2, 0.0, positions=positions).eval()
    x, pos = torch.randn(2 * 3, 5, 16), torch.randn(2 * 3, 5, 16)  # 2 sequences of 3 frames, 5 queries a frame
    with torch.no_grad():
        out = layer(x, pos, batch=2, frames=3)
        moved = layer(x, pos + torch.randn_like(pos), batch=2, frames=3)
        # softmax(f_Q(X^t) f_K(X)^T / sqrt(d)) f_V(X) + X^t, post-norm, for sequence 1's frame 2, head by head
        tokens = x.reshape(2, 15, 16)[1]
        keys = tokens + pos.reshape(2, 15, 16)[1] if positions else tokens
        w_q, w_k, w_v = layer.attn.in_proj_weight.chunk(3)
        b_q, b_k, b_v = layer.attn.in_proj_bias.chunk(3)
        q, k, v = keys[10:] @ w_q.T + b_q, keys @ w_k.T + b_k, tokens @ w_v.T + b_v
        heads = [torch.softmax(qh @ kh.T / 8 ** 0.5, -1) @ vh
                 for qh, kh, vh in zip(q.split(8, -1), k.split(8, -1), v.split(8, -1))]
        attended = layer.attn.out_proj(torch.cat(heads, -1))
    torch.testing.assert_close(out[5], layer.norm(tokens[10:] + attended))
    assert torch.equal(out, moved) != positions  # without positions, the query positions play no part


@pytest.mark.parametrize("shape", [{}, {"enc_levels": 2, "stride4_dim": 16}, {"enc_levels": 1}])
def test_output_shapes_unit_tracks_and_every_parameter_learns(shape):
    model = tiny(**shape).train()
    with torch.no_grad():  # deformable offsets and weights start blind to the query (zero weights), which would
        for layer in model.pixel_decoder.layers:  # hide the level embedding from the gradient until a first step
            layer.attn.sampling_offsets.weight.normal_(0, 0.01)
            layer.attn.attention_weights.weight.normal_(0, 0.01)
    out = model(torch.rand(2, 3, 3, 38, 50))  # not multiples of 32: masks are ceil(size / 4)
    layers = out["layers"]
    assert len(layers) == TINY["dec_layers"] + 1
    for p in layers:
        assert p["logits"].shape == (2, 3, 6, 2)
        assert p["masks"].shape == (2, 3, 6, 10, 13)
        assert p["track"].shape == (2, 3, 6, 8)
        torch.testing.assert_close(p["track"].norm(dim=-1), torch.ones(2, 3, 6))
    assert torch.equal(layers[0]["logits"][:, 0], layers[0]["logits"][:, 2])  # first tokens have seen no image
    sum(p[k].sum() for p in layers[1:] for k in ("logits", "masks", "track")).backward()
    idle = [n for n, p in model.named_parameters() if p.grad is None or not p.grad.abs().sum() > 0]
    assert not idle


def test_lighter_pixel_decoders_keep_the_levels_and_refuse_a_bad_count():
    frames = torch.rand(1, 2, 3, 48, 64)
    shapes = {}
    for enc_levels in (1, 2, 3):
        model = tiny(enc_levels=enc_levels, stride4_dim=8)
        with torch.no_grad():
            features = model.encode(frames.flatten(0, 1))
        shapes[enc_levels] = [tuple(m.shape) for m in features.multi_scale], tuple(features.mask_features.shape)
        decoder = model.pixel_decoder
        assert len(decoder.fpn) == 3 - enc_levels and decoder.layers[0].attn.n_levels == enc_levels
        assert decoder.lateral[0].out_channels == decoder.output[0].out_channels == decoder.coarse_proj.out_channels == 8
    assert shapes[1] == shapes[2] == shapes[3]  # the decoder reads the same strides whichever builds them
    assert tiny(stride4_dim=TINY["hidden_dim"]).pixel_decoder.coarse_proj is None  # today's shape: no projection
    with pytest.raises(ValueError, match="model.enc_levels must be 1, 2 or 3"):
        load_config(None, ["model.enc_levels=4"])
    with pytest.raises(ValueError, match="model.stride4_dim must be a channel count"):
        load_config(None, ["model.stride4_dim=-8"])


def test_encode_decode_equals_forward():
    model = tiny()
    frames = torch.rand(2, 3, 3, 48, 64)
    with torch.no_grad():
        full = model(frames)["layers"]
        batched = model.decode(model.encode(frames.flatten(0, 1)), batch=2, frames=3)["layers"]
        cached = [model.encode(frames[1, t:t + 1]) for t in range(3)]  # a tracker's per-frame cache
        online = model.decode(cached)["layers"]
        with pytest.raises(ValueError, match="batch=4"):
            model.decode(cached, batch=4)
    for f, b, o in zip(full, batched, online):
        for key in f:
            assert torch.equal(f[key], b[key])
            torch.testing.assert_close(o[key], f[key][1:2], atol=1e-3, rtol=1e-3)  # per-frame convs round differently


def test_attention_mask_blocks_outside_previous_mask_but_never_everything():
    logits = torch.full((1, 2, 4, 4), -5.0)
    logits[0, 0, :2, :2] = 5.0  # query 0 covers the top-left quarter; query 1 covers nothing
    mask = attention_mask(logits[:, None], (2, 2), nheads=3)
    assert mask.shape == (3, 2, 4)
    assert mask[:, 0].tolist() == [[False, True, True, True]] * 3
    assert not mask[:, 1].any()


def test_paper_config_builds_and_runs():
    torch.manual_seed(0)
    model = STOW.from_config(ModelConfig(**PAPER)).eval()
    total = sum(p.numel() for p in model.parameters())
    assert 40e6 < total < 60e6, total
    assert len(model.decoder.blocks) == 10 and len(model.pixel_decoder.layers) == 6
    with torch.no_grad():
        layers = model(torch.rand(1, 2, 3, 48, 64))["layers"]
    assert len(layers) == 11
    assert layers[-1]["masks"].shape == (1, 2, 100, 12, 16) and layers[-1]["track"].shape == (1, 2, 100, 256)


def test_resnet50_pretrained_needs_a_local_file():
    with pytest.raises(ValueError, match="backbone_weights"):
        build_backbone(ModelConfig(backbone="resnet50", pretrained=True))


@pytest.mark.parametrize("suffix", [".safetensors", ".pth"])
def test_resnet50_torchvision_state_dict_round_trips_strictly(tmp_path, suffix):
    source = tiny(backbone="resnet50").backbone
    state = source.state_dict()
    for tensor in state.values():
        tensor.uniform_(0.5, 1.5)  # unlike any fresh init, so only a real load matches
    assert {"conv1.weight", "bn1.running_var", "layer1.0.downsample.0.weight", "layer1.0.downsample.1.bias",
            "layer3.5.bn2.weight", "layer4.2.conv3.weight"} <= state.keys()
    assert sum(v.numel() for k, v in state.items() if "running" not in k) == RESNET50_WEIGHTS
    path = tmp_path / f"resnet50{suffix}"
    if suffix == ".safetensors":
        save_file(state, str(path))
    else:  # as torchvision writes it: with its classifier and batch counters
        extra = {"fc.weight": torch.zeros(1000, 2048), "fc.bias": torch.zeros(1000),
                 "bn1.num_batches_tracked": torch.tensor(0)}
        torch.save({**state, **extra}, path)
    loaded = tiny(backbone="resnet50", pretrained=True, backbone_weights=str(path)).backbone
    assert loaded.state_dict().keys() == state.keys()
    assert all(torch.equal(v, state[k]) for k, v in loaded.state_dict().items())

    del state["layer3.0.conv1.weight"]
    incomplete = tmp_path / "incomplete.safetensors"
    save_file(state, str(incomplete))
    with pytest.raises(RuntimeError, match="layer3.0.conv1.weight"):
        build_backbone(ModelConfig(backbone="resnet50", pretrained=True, backbone_weights=str(incomplete)))


def test_training_outputs_carry_the_multi_frame_attention_that_its_loss_teaches():
    # closed gates: the layers' attention leaves the masks, and so the matching, as they are
    model = tiny(multi_frame_gate=True).train()
    frames = torch.rand(1, 3, 3, 48, 64)
    masks = torch.zeros(3, 2, 48, 64, dtype=torch.bool)  # two objects, each in the same place in all 3 frames
    masks[:, 0, 4:20, 4:24], masks[:, 1, 26:44, 30:60] = True, True
    targets = [[{"masks": masks[t], "ids": torch.tensor([4, 5])} for t in range(3)]]
    criterion = STOWCriterion(LossConfig(frame_attention_weight=1.0, num_points=256))
    assert "frame_attention" not in model(frames)["layers"][-1]  # off unless a criterion asks for it: it costs time
    criterion.configure(model)
    layers = model(frames)["layers"]
    with torch.no_grad():  # what the trackers decode leaves it out
        final = model.decode(model.encode(frames.flatten(0, 1)), batch=1, frames=3, final_only=True)["layers"]
    assert "frame_attention" not in layers[0] and "frame_attention" not in final[-1]
    with torch.no_grad():  # validation losses (stow train's val_data) are computed in eval mode
        assert criterion(model.eval()(frames), targets)["frame_attention"] > 0
    model.train()
    q = TINY["num_queries"]
    for layer in layers[1:]:
        assert layer["frame_attention"].shape == (1, 3, q, 3 * q)
        torch.testing.assert_close(layer["frame_attention"].sum(-1), torch.ones(1, 3, q))
    attention = [p for block in model.decoder.blocks for p in block.multi_frame.attn.parameters()]
    optimiser = torch.optim.Adam(attention, lr=1e-2)
    losses = []
    for _ in range(20):
        torch.manual_seed(0)
        terms = criterion(model(frames), targets)
        losses.append(float(terms["frame_attention"].detach()))
        optimiser.zero_grad()
        terms["frame_attention"].backward()
        optimiser.step()
    uniform = -3 * math.log(2 / (3 * q))  # each layer's matched query spreading evenly over the 3 x q queries
    assert losses[0] > 0.8 * uniform and losses[-1] < 0.3 * uniform, " ".join(f"{v:.2f}" for v in losses)


@pytest.mark.parametrize("detached", [False, True])
def test_detached_attention_supervision_trains_the_layers_projections_alone(detached):
    model = tiny().train()
    frames = torch.rand(1, 2, 3, 48, 64)
    masks = torch.zeros(2, 1, 48, 64, dtype=torch.bool)
    masks[:, 0, 4:20, 4:24] = True
    targets = [[{"masks": masks[t], "ids": torch.tensor([7])} for t in range(2)]]
    criterion = STOWCriterion(LossConfig(frame_attention_weight=1.0, frame_attention_detach=detached, num_points=256))
    criterion.configure(model)
    torch.manual_seed(0)
    outputs = model(frames)
    model.frame_attention = False
    plain = model(frames)["layers"]
    terms = criterion(outputs, targets)
    sum(v for k, v in terms.items() if k.startswith("frame_attention")).backward()
    for layer, without in zip(outputs["layers"], plain):  # the same forward pass either way
        torch.testing.assert_close(layer["masks"], without["masks"])
    projections = [block.multi_frame.attn.in_proj_weight.grad for block in model.decoder.blocks]
    assert all(g is not None and g.abs().sum() > 0 for g in projections)
    feature_grad = model.decoder.query_feat.weight.grad
    assert (feature_grad is None or not feature_grad.any()) == detached
