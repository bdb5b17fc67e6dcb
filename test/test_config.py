"""Config: typed dataclasses from YAML; unknown keys and wrong types name file, key, type."""
from __future__ import annotations

import pytest

from light3dpose_ros.config import Config, ConfigError, load_config, share_file


def test_default_yaml_is_the_defaults():
    path = share_file("config/default.yaml")
    assert path.is_file()
    assert load_config(path) == Config()


def test_partial_file_overrides(tmp_path):
    p = tmp_path / "c.yaml"
    p.write_text("estimator:\n  device: cuda\n  grid: {shape: [64, 64, 32], voxel_size: 0.075}\n")
    cfg = load_config(p)
    assert cfg.estimator.device == "cuda"
    assert cfg.estimator.grid.shape == (64, 64, 32) and cfg.estimator.grid.voxel_size == 0.075
    assert cfg.sync.slop == Config().sync.slop


@pytest.mark.parametrize("text, message", [
    ("estimator:\n  devise: cpu\n", r"unknown key\(s\) \['estimator.devise'\]"),
    ("estimator:\n  grid: {shape: [32, 32]}\n", r"key 'estimator.grid.shape': expected 3 values"),
    ("sync:\n  queue_size: ten\n", r"key 'sync.queue_size': expected int, got 'ten'"),
    ("sync:\n  slop: true\n", r"key 'sync.slop': expected float"),
    ("- a\n- b\n", r"expected a mapping at the top level"),
])
def test_bad_config_names_file_key_and_type(tmp_path, text, message):
    p = tmp_path / "bad.yaml"
    p.write_text(text)
    with pytest.raises(ConfigError, match=message) as info:
        load_config(p)
    assert str(p) in str(info.value)
