"""Target estimate fusion: inverse-variance weighting, camera outranking sonar, replan signal."""

import math
import random

import pytest

from services.frigg_autonomy.tracking import TargetTracker, TrackingError


def test_two_fixes_of_one_sensor_are_weighted_by_their_variance():
    tr = TargetTracker((0.0, 0.0, 10.0))
    tr.update("sonar", 10.0, 0.0, 10.0, 1.0)
    tr.update("sonar", 13.0, 0.0, 10.0, 2.0)  # weights 1 and 1/4: (10 + 13/4) / 1.25 = 10.6
    e = tr.estimate
    assert e.north == pytest.approx(10.6) and e.source == "sonar" and e.count == 2
    assert e.sigma == pytest.approx(1.0 / math.sqrt(1.25))


def test_fusion_beats_overwriting_on_noisy_fixes():
    rng = random.Random(3)
    truth = (100.0, 50.0, 20.0)
    tr = TargetTracker((90.0, 40.0, 20.0))
    last = None
    for _ in range(50):
        last = tuple(t + rng.gauss(0, 1.0) for t in truth)
        tr.update("sonar", *last, 1.0)
    assert math.dist(tr.estimate.position, truth) < 0.5
    assert math.dist(tr.estimate.position, truth) < math.dist(last, truth)


def test_camera_outranks_sonar_and_sonar_no_longer_moves_it():
    tr = TargetTracker((0.0, 0.0, 10.0))
    tr.update("sonar", 10.0, 0.0, 10.0, 0.3)
    assert tr.update("camera", 11.0, 1.0, 10.0, 0.05) is True  # better sensor: replan
    assert tr.estimate.position == (11.0, 1.0, 10.0) and tr.estimate.source == "camera"
    tr.mark_planned()
    assert tr.update("sonar", 20.0, 0.0, 10.0, 0.01) is False
    assert tr.estimate.position == (11.0, 1.0, 10.0)


def test_replan_only_when_the_estimate_moved_enough():
    tr = TargetTracker((0.0, 0.0, 10.0))
    assert tr.update("sonar", 3.0, 0.0, 10.0, 0.5) is True
    tr.mark_planned()
    assert tr.update("sonar", 3.2, 0.0, 10.0, 0.5) is False  # moves 0.1 m
    assert tr.update("sonar", 8.0, 0.0, 10.0, 0.1) is True


def test_bad_detections_are_refused_with_a_reason():
    tr = TargetTracker((0.0, 0.0, 10.0))
    with pytest.raises(TrackingError, match="unknown detection sensor 'lidar'"):
        tr.update("lidar", 1.0, 1.0, 1.0, 1.0)
    with pytest.raises(TrackingError, match="must be finite"):
        tr.update("sonar", math.nan, 1.0, 1.0, 1.0)
