"""Browser fixtures: pytest-playwright with Debian's Chromium (Playwright cannot download its own here).
Where Chromium is missing the browser tests are skipped, except in CI (env CI set), where they fail.
And the small log of GroundTruth samples the replay and Foxglove tests read back."""

from __future__ import annotations

import json
import os
import shutil
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest

from common.codec import encode
from common.messages import GroundTruth
from rov.recorder import Derive, Recorder

CHROMIUM_ARGS = [
    "--no-sandbox",
    "--disable-gpu",
    "--disable-dev-shm-usage",
    # the page's 10 Hz keep-alive must not be throttled on a busy machine
    "--disable-background-timer-throttling",
    "--disable-renderer-backgrounding",
    "--disable-backgrounding-occluded-windows",
]


def chromium_or_skip() -> str:
    exe = shutil.which("chromium") or shutil.which("chromium-browser")
    if exe is None:
        if os.environ.get("CI"):
            pytest.fail("chromium is not installed, and the browser tests never skip in CI (apt-get install chromium)")
        pytest.skip("chromium is not installed (apt-get install chromium)")
    return exe


@pytest.fixture(scope="session")
def browser_type_launch_args(browser_type_launch_args: dict[str, Any]) -> dict[str, Any]:
    return {**browser_type_launch_args, "executable_path": chromium_or_skip(), "headless": True, "args": CHROMIUM_ARGS}


@pytest.fixture(scope="session")
def browser_context_args(browser_context_args: dict[str, Any]) -> dict[str, Any]:
    return {**browser_context_args, "viewport": {"width": 1400, "height": 900}}


def truth(k: int, heading: float = 0.0) -> GroundTruth:
    """Step ``k`` of a straight run north at 1 m/s from (100, 200), 10 m deep: t = 0.1 k, north = 100 + 0.1 k."""
    return GroundTruth(
        step=k,
        t_s=k * 0.1,
        north=100.0 + k * 0.1,
        east=200.0,
        depth=10.0,
        heading=heading,
        u=1.0,
        v=0.0,
        w=0.0,
        r=0.0,
        speed=1.0,
        altitude=20.0,
        thrust=[0.0] * 5,
    )


def write_truth_log(
    path: Path,
    scenario: dict[str, Any],
    steps: int,
    heading: float = 0.0,
    each_step: Callable[[Recorder, int], None] | None = None,
    derive: Derive | None = None,
) -> dict[str, Any]:
    """A small log by the real recorder: the scenario attached, ``steps`` GroundTruth samples (:func:`truth`),
    ``each_step(recorder, k)`` after each for the test's own samples; the recorder's statistics."""
    rec = Recorder(path, derive=derive)
    rec.attach("scenario.json", "application/json", json.dumps(scenario).encode())
    for k in range(steps):
        rec.submit("rov/minerva/verdandi/truth", encode(truth(k, heading)))
        if each_step is not None:
            each_step(rec, k)
    return rec.close()
