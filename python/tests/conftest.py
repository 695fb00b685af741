"""Shared paths: the authors' reference data (../shared/reference next to the repository, or
EDDY_REFERENCE), the repository's weights, and the eddy-sim binary (EDDY_SIM, else
target/release/eddy-sim under CARGO_TARGET_DIR or the repository)."""

import os
import pathlib

import pytest

REPO = pathlib.Path(__file__).resolve().parents[2]
REFERENCE = pathlib.Path(os.environ.get("EDDY_REFERENCE", REPO.parent / "shared" / "reference"))


def reference(name: str) -> pathlib.Path:
    path = REFERENCE / name
    if not path.exists():
        pytest.fail(f"reference file {path} is missing (set EDDY_REFERENCE to the authors' reference data)")
    return path


def eddy_sim_binary() -> pathlib.Path:
    if "EDDY_SIM" in os.environ:
        return pathlib.Path(os.environ["EDDY_SIM"])
    target = pathlib.Path(os.environ.get("CARGO_TARGET_DIR", REPO / "target"))
    path = target / "release" / "eddy-sim"
    if not path.exists():
        pytest.fail(f"{path} is missing: cargo build --release -p eddy-sim-cli (or set EDDY_SIM)")
    return path


IQN_WEIGHTS = REPO / "weights" / "iqn.eddy"
DQN_WEIGHTS = REPO / "weights" / "dqn.eddy"
