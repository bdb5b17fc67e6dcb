"""The commit-msg hook (.ci/check_commit_msg.py), run the way git runs it: on a file."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest
import yaml
from conftest import REPO

SCRIPT = REPO / ".ci" / "check_commit_msg.py"


def _hook(tmp_path: Path, message: str) -> subprocess.CompletedProcess[str]:
    path = tmp_path / "COMMIT_EDITMSG"
    path.write_text(message, encoding="utf-8")
    return subprocess.run(
        [sys.executable, str(SCRIPT), str(path)], capture_output=True, text=True, timeout=60
    )


@pytest.mark.parametrize(
    ("message", "accepted"),
    [
        ("calib: one Camera validation for every format\n", True),
        ("x" * 71 + "\n\nA body line may be as long as it likes: " + "y" * 200 + "\n", True),
        ("# git's comment lines come first here and are skipped " + "#" * 40 + "\nsync: drop a loop\n", True),
        ("x" * 72 + "\n", False),
        ("area: " + "a subject that goes on and on " * 4 + "\n\nbody\n", False),
        ("\n\n# only comments\n", False),
    ],
)
def test_subjects_of_72_characters_or_more_are_refused(tmp_path: Path, message: str, accepted: bool) -> None:
    proc = _hook(tmp_path, message)
    assert (proc.returncode == 0) is accepted, proc.stderr
    if not accepted:
        assert proc.stderr.startswith("commit refused:")


def test_the_pre_commit_config_runs_it_as_the_commit_msg_hook() -> None:
    config = yaml.safe_load((REPO / ".pre-commit-config.yaml").read_text())
    hooks = [h for repo in config["repos"] for h in repo["hooks"]]
    msg_hooks = [h for h in hooks if "commit-msg" in h.get("stages", ())]
    assert [h["entry"].split()[-1] for h in msg_hooks] == [".ci/check_commit_msg.py"]
    assert "commit-msg" in config["default_install_hook_types"]
    entries = [h["entry"] for h in hooks]
    for tool in (".venv/bin/ruff check", ".venv/bin/ruff format --check", "-m mypy"):
        assert any(tool in e for e in entries), f"no hook runs {tool}: {entries}"
