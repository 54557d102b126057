"""Fixtures shared by several test files (helpers that are plain functions live in tests/*_helpers.py).

- ``cfg_file``: the log tests' config (:data:`logs_helpers.CFG`) written to ``tmp_path/cfg.yaml``;
- ``paper_cfg``: the paper's pipeline config, ``pipelines/ardrone2.yaml``, loaded once per module;
- ``fresh_build``: ``tmp_path/build``, a copy of the pristine build of :func:`robustness_helpers.pristine_build`
  that a test may modify.
"""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest

from logs_helpers import CFG
from tbmpc_cli.core.config import Config, load_config

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture
def cfg_file(tmp_path: Path) -> Path:
    p = tmp_path / "cfg.yaml"
    p.write_text(CFG)
    return p


@pytest.fixture(scope="module")
def paper_cfg() -> Config:
    return load_config(ROOT / "pipelines" / "ardrone2.yaml")


@pytest.fixture
def fresh_build(tmp_path: Path) -> Path:
    from robustness_helpers import pristine_build  # runs the pipeline on first use only

    b = tmp_path / "build"
    shutil.copytree(pristine_build(), b)
    return b
