"""Config files and key=value overrides get the types of the fields they set, or one clear error."""

from __future__ import annotations

import pytest

from stow.config import load_config


def test_overrides_take_the_field_types():
    cfg = load_config("configs/paper-shelf.yaml", [
        "train.lr=3e-4", "train.iterations=1e4", "train.lr_steps=[1e4, 12000]", "train.size=[256,192]",
        "train.val_data=null", "train.out=2024", "model.multi_frame=false",
    ])
    assert cfg.train.lr == 3e-4 and cfg.train.iterations == 10000 and cfg.train.lr_steps == (10000, 12000)
    assert cfg.train.size == (256, 192) and cfg.train.val_data is None and cfg.train.out == "2024"
    assert cfg.model.multi_frame is False and cfg.model.backbone == "resnet50"
    assert load_config(None, ["train.lr_steps=14000"]).train.lr_steps == (14000,)


@pytest.mark.parametrize("override, message", [
    ("train.size=320", "needs a list like [320, 240]"),
    ("train.iterations=1.5", "needs a whole number"),
    ("train.lr=fast", "needs a number"),
    ("train.speed=3", "unknown config key train.speed"),
    ("fit.lr=3", "unknown config section 'fit'"),
    ("lr=3", "must look like section.key=value"),
])
def test_bad_overrides_are_named(override, message):
    with pytest.raises(ValueError, match=message.replace("[", r"\[").replace("]", r"\]")):
        load_config(None, [override])


def test_bad_files_are_named(tmp_path):
    broken = tmp_path / "broken.yaml"
    broken.write_text("model: [unclosed\n")
    with pytest.raises(ValueError, match="broken.yaml is not valid YAML"):
        load_config(broken)
    flat = tmp_path / "flat.yaml"
    flat.write_text("- 1\n- 2\n")
    with pytest.raises(ValueError, match="flat.yaml must map the sections"):
        load_config(flat)
    with pytest.raises(FileNotFoundError, match="missing.yaml not found"):
        load_config(tmp_path / "missing.yaml")
