"""Shared fixtures: the genuine KITTI sample files of ../shared/kitti_samples (skipped when absent)."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parent.parent
# The genuine KITTI files live beside the checkout (../shared/kitti_samples); DEPTHSEG_KITTI_SAMPLES points elsewhere.
SAMPLES = Path(os.environ.get("DEPTHSEG_KITTI_SAMPLES", REPO.parent / "shared" / "kitti_samples"))


@pytest.fixture(scope="session")
def samples() -> Path:
    """Root of the real KITTI samples; tests using it skip with a reason when the folder is missing."""
    if not SAMPLES.is_dir():
        pytest.skip(f"real KITTI samples not found at {SAMPLES} (set DEPTHSEG_KITTI_SAMPLES to use others)")
    return SAMPLES


@pytest.fixture(scope="session")
def quick_demo(tmp_path_factory):
    """The suite's one ``depthseg demo --quick``, from a non-editable install where one can be built
    (:mod:`tests.quick_demo`)."""
    from .quick_demo import quick_demo_run

    return quick_demo_run(tmp_path_factory.mktemp("quick_demo"))
