# The checks of `make lint` before each commit, run from the project's venv (`make setup`):
#   .venv/bin/python -m pip install pre-commit && .venv/bin/pre-commit install
# installs both hook types below (pre-commit and commit-msg).
default_install_hook_types: [pre-commit, commit-msg]
repos:
  - repo: local
    hooks:
      - id: ruff-check
        name: ruff check
        entry: .venv/bin/ruff check --force-exclude
        language: system
        types: [python]
      - id: ruff-format
        name: ruff format --check
        entry: .venv/bin/ruff format --check --force-exclude
        language: system
        types: [python]
      - id: mypy
        name: mypy (files and settings from pyproject.toml)
        entry: .venv/bin/python -m mypy
        language: system
        types: [python]
        pass_filenames: false
      - id: mypy-tests
        name: mypy over the tests and benchmarks (as make lint)
        entry: .venv/bin/python -m mypy --allow-untyped-defs --allow-incomplete-defs test bench
        language: system
        types: [python]
        pass_filenames: false
      - id: commit-subject
        name: commit subject under 72 characters
        entry: .venv/bin/python .ci/check_commit_msg.py
        language: system
        stages: [commit-msg]
