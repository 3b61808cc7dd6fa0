import threading
import time

from common.lockstep import Inbox


def test_wait_all_returns_missing_then_succeeds_when_inputs_arrive():
    ib = Inbox()
    ib.put("a", 3, "A3")
    assert ib.wait_all({"a": 3, "b": 2}, 0.05) == ["b"]
    threading.Timer(0.05, ib.put, ("b", 2, "B2")).start()
    t0 = time.monotonic()
    assert ib.wait_all({"a": 3, "b": 2}, 2.0) == []
    assert time.monotonic() - t0 < 1.0
    assert ib.get("b", 2) == "B2" and ib.get("b", 1) is None


def test_latest_and_keep():
    ib = Inbox(keep=3)
    assert ib.latest("clock") is None
    for k in range(5):
        ib.put("clock", k, k)
    assert ib.latest("clock") == (4, 4)
    assert ib.get("clock", 0) is None  # only the last `keep` are kept


def test_a_step_with_two_samples_of_one_topic_waits_for_both():
    """Verdandi can publish a sonar and a camera detection in one step; its clock lists the topic twice, and
    zenoh may deliver the clock between the two (ordering is per key): the step must wait for the second."""
    from types import SimpleNamespace

    ib = Inbox()
    ib.put("clock", 7, SimpleNamespace(published=["sensors", "detection", "detection"]))
    ib.put("detection", 7, ("sonar", 1.0))
    companions = {"clock": ("detection",)}
    assert ib.wait_step({"clock": 7}, companions, 0.05) == ["detection"]
    ib.put("detection", 7, ("sonar", 1.0))  # a re-send of the same sample is not the second one
    assert ib.wait_step({"clock": 7}, companions, 0.05) == ["detection"]
    threading.Timer(0.05, ib.put, ("detection", 7, ("camera", 2.0))).start()
    assert ib.wait_step({"clock": 7}, companions, 2.0) == []
    assert ib.count("detection", 7) == 2
