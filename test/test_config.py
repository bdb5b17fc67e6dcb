"""Config: typed dataclasses from YAML; unknown keys and wrong types name file, key, type."""

from __future__ import annotations

import dataclasses

import pytest
import yaml

from light3dpose_ros import config
from light3dpose_ros.config import (
    Config,
    ConfigError,
    SyncConfig,
    check,
    default_yaml,
    load_config,
    share_file,
)
from light3dpose_ros.ros import params


@pytest.mark.parametrize(
    "relative, text", [("config/default.yaml", default_yaml), ("config/node.yaml", params.node_yaml)]
)
def test_shipped_yaml_is_written_from_the_dataclasses(relative, text):
    """The files are generated (`python -m light3dpose_ros.config`, `... .ros.params`)."""
    assert share_file(relative).read_text() == text(), f"{relative} is stale: regenerate it"


def test_the_written_yaml_reads_back_as_the_defaults(tmp_path):
    path = tmp_path / "default.yaml"
    path.write_text(default_yaml())
    assert load_config(path) == Config()
    path.write_text(params.node_yaml())
    values = yaml.safe_load(path.read_text())["light3dpose"]["ros__parameters"]
    assert values == {k: d for k, (d, _) in params.declarations(params.NodeSettings).items()}
    s = params.settings(params.NodeSettings, values)
    assert s == params.NodeSettings() and s.cameras == [] and s.min_cameras == 0


def test_every_default_is_in_its_own_range():
    for cls in (
        config.GridConfig,
        config.Views2DConfig,
        config.DecodeConfig,
        config.TrackerConfig,
        config.EstimatorConfig,
        SyncConfig,
        params.NodeSettings,
        params.ViewSettings,
        params.FusionSettings,
    ):
        obj = cls()
        for f in dataclasses.fields(cls):
            assert f.metadata.get("help") or dataclasses.is_dataclass(getattr(obj, f.name)), (
                f"{cls.__name__}.{f.name} has no description"
            )
            if "range" in f.metadata:
                check(cls, f.name, getattr(obj, f.name), cls.__name__)


@pytest.mark.parametrize(
    "name, value, expected",
    [
        ("queue_size", 0, ">= 1"),
        ("slop", 0.0, "> 0 and < 1e9"),
        ("slop", 1e9, "> 0 and < 1e9"),
        ("slop", float("nan"), "> 0"),
        ("min_cameras", -1, ">= 0"),
    ],
)
def test_a_value_out_of_range_names_source_key_and_range(name, value, expected):
    with pytest.raises(ConfigError, match=f"^here: key '{name}': expected {expected}"):
        check(SyncConfig, name, value, "here")
    check(SyncConfig, name, getattr(SyncConfig(), name), "here")


def test_partial_file_overrides(tmp_path):
    p = tmp_path / "c.yaml"
    p.write_text("estimator:\n  device: cuda\n  grid: {shape: [64, 64, 32], voxel_size: 0.075}\n")
    cfg = load_config(p)
    assert cfg.estimator.device == "cuda"
    assert cfg.estimator.grid.shape == (64, 64, 32) and cfg.estimator.grid.voxel_size == 0.075
    assert cfg.sync.slop == Config().sync.slop


@pytest.mark.parametrize(
    "text, message",
    [
        ("estimator:\n  devise: cpu\n", r"unknown key\(s\) \['estimator.devise'\]"),
        ("estimator:\n  grid: {shape: [32, 32]}\n", r"key 'estimator.grid.shape': expected 3 values"),
        ("sync:\n  queue_size: ten\n", r"key 'sync.queue_size': expected int, got 'ten'"),
        ("sync:\n  slop: true\n", r"key 'sync.slop': expected float"),
        ("sync:\n  queue_size: 0\n", r"key 'sync.queue_size': expected >= 1, got 0"),
        ("- a\n- b\n", r"expected a mapping at the top level"),
    ],
)
def test_bad_config_names_file_key_and_type(tmp_path, text, message):
    p = tmp_path / "bad.yaml"
    p.write_text(text)
    with pytest.raises(ConfigError, match=message) as info:
        load_config(p)
    assert str(p) in str(info.value)


def test_command_line_overrides_keep_what_is_not_given_and_check_min_cameras() -> None:
    cfg = config.command_line_overrides(config.Config(), device="", model=None, backend="torch")
    assert (cfg.estimator.device, cfg.estimator.model, cfg.estimator.backend) == ("cpu", "", "torch")
    cfg.estimator.model = "m.pt"
    assert config.command_line_overrides(cfg, model="").estimator.model == ""  # "" is a value
    assert not config.command_line_overrides(config.Config(), track=False).estimator.tracker.enabled
    assert config.command_line_overrides(config.Config(), min_cameras=3).sync.min_cameras == 3
    with pytest.raises(config.ConfigError, match="--min-cameras"):
        config.command_line_overrides(config.Config(), min_cameras=-1)
