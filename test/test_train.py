"""Training: a few CPU steps lower the loss; checkpoints carry their config and resume."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch
from conftest import fit_volumetric_net

from light3dpose_ros.cli import main
from light3dpose_ros.config import GridConfig
from light3dpose_ros.model.volumetric import load_checkpoint
from light3dpose_ros.synth.scenes import SceneConfig
from light3dpose_ros.train import learning_rate, make_batch

pytestmark = pytest.mark.slow


def test_a_few_steps_lower_the_loss() -> None:
    torch.manual_seed(0)
    rng = np.random.default_rng(0)
    crop = GridConfig((8, 8, 8), 0.15, (0.0, 0.0, 1.2))
    x, target, stats = make_batch(rng, SceneConfig(views=(2, 3), people=(1, 2)), crop, "paf3d", 2, 0.15, 0.15)
    assert x.shape == (2, 53, 8, 8, 8) and target.shape == (2, 53, 8, 8, 8)
    assert stats["people_in_crop"] >= 1
    _, losses = fit_volumetric_net(x, target, 8)
    assert losses[-1] < 0.8 * losses[0], losses


def tiny_run(out: Path) -> list[str]:
    """`train` options of a run that takes seconds: a 4-wide V2V on 8^3 crops, one sample a step."""
    small = "--batch-size 1 --crop 8 8 8 --v2v-width 4 --views 1 2 --people 1 2 --workers 0"
    return ["--out", str(out), *small.split(), "--no-progress", "--log-every", "1", "--precision", "fp32"]


def test_step_decay_follows_the_paper_ratio() -> None:
    assert learning_rate(0, 2e-3, 0.3, 100) == 2e-3
    assert abs(learning_rate(250, 2e-3, 0.3, 100) - 2e-3 * 0.09) < 1e-12


def test_train_command_writes_a_resumable_checkpoint_with_its_config(tmp_path) -> None:
    out = tmp_path / "run"
    common = ["train", *tiny_run(out)]
    assert main([*common, "--steps", "2"]) == 0
    _net, cfg, extra = load_checkpoint(out / "last.pt")
    assert cfg.v2v_width == 4 and tuple(cfg.grid.shape) == (32, 32, 16)
    assert extra["step"] == 2 and extra["train"]["crop"] == [8, 8, 8]
    assert len(extra["history"]) == 2
    assert main([*common, "--steps", "3", "--resume"]) == 0
    _, _, extra = load_checkpoint(out / "last.pt")
    assert extra["step"] == 3
    assert main(["train", "--out", str(tmp_path / "none"), "--resume", "--no-progress"]) == 2


def test_sigterm_ends_a_run_with_a_checkpoint_at_the_step_reached(tmp_path) -> None:
    """kill (SIGTERM) between checkpoints: the run stops at a step boundary, writes last.pt with
    that step and exits 0, so --resume loses nothing."""
    import signal
    import subprocess
    import sys

    out = tmp_path / "run"
    cmd = [sys.executable, "-m", "light3dpose_ros.cli", "train", *tiny_run(out)]
    cmd += ["--steps", "100000", "--checkpoint-minutes", "60"]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    assert proc.stdout is not None  # a pipe
    lines: list[str] = []
    for line in proc.stdout:  # wait for step 2
        lines.append(line)
        if line.startswith('train: {"step": 2,'):
            proc.send_signal(signal.SIGTERM)
            break
    rest, _ = proc.communicate(timeout=120)
    assert proc.returncode == 0, "".join(lines) + rest
    assert "SIGTERM at step" in rest
    _, _, extra = load_checkpoint(out / "last.pt")
    assert 2 <= extra["step"] < 100000


def test_train_starts_a_3_front_from_a_7_front_checkpoint(tmp_path) -> None:
    """--init with --v2v-front-kernel 3: the run's checkpoint has the 3^3 front, and every
    weight but the front's starts from --init's."""
    from light3dpose_ros.model.volumetric import VolumetricConfig, VolumetricNet, save_checkpoint

    init = VolumetricNet(VolumetricConfig(v2v_width=4))
    save_checkpoint(tmp_path / "init.pt", init)
    out = tmp_path / "run"
    args = ["train", *tiny_run(out), "--init", str(tmp_path / "init.pt"), "--v2v-front-kernel", "3"]
    assert main([*args, "--steps", "1", "--lr", "0"]) == 0
    net, cfg, _ = load_checkpoint(out / "last.pt")
    assert cfg.v2v_front_kernel == 3 and net.v2v.front_conv.weight.shape[-1] == 3
    start = dict(init.named_parameters())
    for name, value in net.named_parameters():  # lr 0: still the weights it started from
        if name != "v2v.front.0.0.weight":
            torch.testing.assert_close(value, start[name], msg=name)
