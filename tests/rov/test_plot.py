"""`rov plot` and report.md from a synthetic log: real PNG images, the timeline with layers, and a clear
error for a directory without a log."""

from __future__ import annotations

import json
import math
import subprocess
import sys

import matplotlib.image as mpimg
import pytest

from common.codec import encode
from common.expect import evaluate
from common.messages import Event, GroundTruth, MissionStatus, NavEstimate, ObstacleReport, Setpoint
from common.scenario import parse_scenario
from rov.plot import FIGURES, PlotError, load_run, plot_run
from rov.recorder import Recorder
from rov.report import stretches, write_report
from tests.conftest import ROOT, TRANSIT_DEMO

V = "rov/minerva"


def make_run(tmp_path):
    text = TRANSIT_DEMO.read_text().replace(
        "  obstacles: []", "  obstacles: [{id: 1, north: 7036905, east: 570126, depth: 15, diameter: 2}]"
    )
    sc = parse_scenario(text)
    rec = Recorder(tmp_path / "mission.mcap")
    rec.attach("scenario.json", "application/json", sc.model_dump_json().encode())
    n = 600
    for k in range(n):
        t = k * 0.1
        north, east = 7036892 + 40 * k / n, 570128 - 16 * k / n
        action, layer = ("Transit", "deliberative") if k < 300 or k >= 350 else ("ObstacleAvoidance", "reactive")
        common = dict(step=k, t_s=t, north=north, east=east, depth=15.0, heading=-0.38)
        vel = dict(u=0.3, v=0.0, w=0.0, r=0.0)
        rec.submit(
            f"{V}/verdandi/truth",
            encode(GroundTruth(**common, **vel, speed=0.3, altitude=25.0, thrust=[0.0] * 5)),
        )
        rec.submit(f"{V}/njord/nav", encode(NavEstimate(**common, **vel, quality=1.0)))
        rec.submit(f"{V}/frigg/setpoint", encode(Setpoint(**common, action=action, surge=0.3, layer=layer)))
        status = dict(step=k, t_s=t, state="running", action=action, layer=layer, plan=[], plan_index=0)
        rec.submit(f"{V}/frigg/status", encode(MissionStatus(**status, north=north, east=east, depth=15.0)))
        near = 280 <= k < 360
        rep = ObstacleReport(step=k, t_s=t, detected=near, north=7036905, east=570126, depth=15, diameter=2)
        rec.submit(f"{V}/vslam/obstacle", encode(rep.model_copy(update={"obstacle_id": 1 if near else None})))
    rec.submit(f"{V}/frigg/events", encode(Event(source="frigg", kind="plan", t_s=0.0, message="(a) (b)")))
    rec.close()
    summary = {
        "scenario": sc.name,
        "seed": 1,
        "end_state": "completed",
        "completed": True,
        "end_reason": "ok",
        "collisions": 0,
        "final_position_error_m": 0.2,
        "plans": [{"t_s": 0.0, "reason": "initial", "method": "hps", "steps": ["(a)", "(b)"]}],
        "replans": [{"t_s": 30.0, "reason": "obstacle"}],
        "actions": [{"name": "Transit"}],
    }
    summary["expectations"] = evaluate(sc.expect, summary)
    (tmp_path / "summary.json").write_text(json.dumps(summary))
    return tmp_path


def test_figures_are_real_images_and_the_report_lists_the_run(tmp_path):
    d = make_run(tmp_path)
    log = load_run(d)
    assert len(log.truth.t) == 600 and log.obstacles[0]["id"] == 1
    assert [x["obstacle_id"] for x in log.detections] == [1]  # first detection only
    assert math.isclose(log.detections[0]["vehicle"]["north"], log.truth.n[280])
    figures = plot_run(d, log)
    assert [f.name for f in figures] == list(FIGURES)
    for f in figures:
        assert f.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
        img = mpimg.imread(f)
        assert img.shape[0] > 300 and img.shape[1] > 300
        assert img[..., :3].std() > 0.05  # not a blank canvas
    rows = stretches(log)
    assert [(r["action"], r["layer"]) for r in rows] == [
        ("Transit", "deliberative"),
        ("ObstacleAvoidance", "reactive"),
        ("Transit", "deliberative"),
    ]
    assert rows[1]["start_s"] == pytest.approx(30.0) and rows[1]["end_s"] == pytest.approx(35.0)
    report = write_report(d, figures, log).read_text()
    for part in ("## Expectations", "## Plans", "## Action timeline", "## Replans", "`obstacle`", "reactive"):
        assert part in report
    assert "| `final_position_error_m` | le 1 | 0.2 | pass |" in report
    assert "![trajectory_ne](trajectory_ne.png)" in report


def test_rov_plot_command(tmp_path):
    d = make_run(tmp_path)
    p = subprocess.run(
        [sys.executable, "-m", "rov.cli", "plot", str(d)], capture_output=True, text=True, cwd=ROOT, timeout=120
    )
    assert p.returncode == 0, p.stderr
    assert (d / "report.md").exists() and (d / "states.png").exists()
    empty = tmp_path / "empty"
    empty.mkdir()
    p = subprocess.run([sys.executable, "-m", "rov.cli", "plot", str(empty)], capture_output=True, text=True, cwd=ROOT)
    assert p.returncode == 2 and "no mission log" in p.stderr
    with pytest.raises(PlotError):
        load_run(empty)
