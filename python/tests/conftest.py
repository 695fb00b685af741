"""Shared paths: the authors' reference data (../shared/reference next to the repository, or
EDDY_REFERENCE; the multi-vessel data ../shared/reference-multi, or EDDY_REFERENCE_MULTI, or
one file by the variable the Rust tests read, e.g. EDDY_GOLDEN_ENV_MULTI), the repository's
weights, and the eddy-sim binary (EDDY_SIM, else target/release/eddy-sim under
CARGO_TARGET_DIR or the repository)."""

import os
import pathlib

import pytest

REPO = pathlib.Path(__file__).resolve().parents[2]
REFERENCE = pathlib.Path(os.environ.get("EDDY_REFERENCE", REPO.parent / "shared" / "reference"))
REFERENCE_MULTI = pathlib.Path(os.environ.get("EDDY_REFERENCE_MULTI", REPO.parent / "shared" / "reference-multi"))


def reference(name: str) -> pathlib.Path:
    path = REFERENCE / name
    if not path.exists():
        pytest.fail(f"reference file {path} is missing (set EDDY_REFERENCE to the authors' reference data)")
    return path


def reference_multi(name: str, var: str) -> pathlib.Path:
    """The multi-vessel reference file ``name``, or the file the variable ``var`` names."""
    path = pathlib.Path(os.environ[var]) if var in os.environ else REFERENCE_MULTI / name
    if not path.exists():
        pytest.fail(f"reference file {path} is missing (set {var}, or EDDY_REFERENCE_MULTI to the multi-vessel data)")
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
