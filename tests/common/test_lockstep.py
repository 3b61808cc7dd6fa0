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


def test_a_waiter_is_woken_by_what_it_waits_for_not_by_other_inputs():
    """A step gets many samples it does not wait for; each wake-up costs a thread switch, so a put of another
    input must leave the waiter asleep, and a put of a missing one must still wake it at once."""
    ib = Inbox()
    wakeups = 0
    real_wait = ib._cond.wait

    def counting_wait(timeout: float | None = None) -> bool:
        nonlocal wakeups
        woke = real_wait(timeout)
        wakeups += woke  # a notify, not the timeout
        return woke

    ib._cond.wait = counting_wait  # type: ignore[method-assign]
    done: list[list[str]] = []
    t = threading.Thread(target=lambda: done.append(ib.wait_all({"ack": 5, "nav": 4}, 5.0)))
    t.start()
    time.sleep(0.05)
    for k in range(20):
        ib.put("truth", k, k)  # not waited for
    time.sleep(0.05)
    assert wakeups == 0 and not done
    ib.put("nav", 4, "N4")  # one of the two: woken, still missing "ack"
    time.sleep(0.05)
    assert wakeups == 1 and not done
    t0 = time.monotonic()
    ib.put("ack", 5, "A5")
    t.join(2.0)
    assert done == [[]] and time.monotonic() - t0 < 1.0
    assert ib._waiting == []  # nobody registered once it returned


def test_a_signal_while_the_stop_event_is_locked_neither_blocks_nor_is_lost() -> None:
    """A handler runs between two bytecodes of the main thread, which may hold the stop event's lock (inside its
    set or wait): the old handler set the event itself and deadlocked on a second SIGTERM. Here the lock is
    held while the handler runs; it must return at once, and the stop must follow once the lock is free."""
    import logging
    import signal

    from common.session import stop_on_signals

    saved = signal.getsignal(signal.SIGINT), signal.getsignal(signal.SIGTERM)
    stop = threading.Event()
    try:
        stop_on_signals(stop, logging.getLogger("test"))
        handler = signal.getsignal(signal.SIGTERM)
        assert callable(handler)
        with stop._cond:  # what the main thread holds inside Event.set / Event.wait
            t = threading.Thread(target=handler, args=(signal.SIGTERM, None), daemon=True)
            t.start()
            t.join(1.0)
            assert not t.is_alive(), "the handler blocked on the stop event's lock"
            assert not stop.is_set()
        assert stop.wait(2.0), "the signal was lost"
    finally:
        signal.signal(signal.SIGINT, saved[0])
        signal.signal(signal.SIGTERM, saved[1])


def test_on_signals_restores_the_old_handlers_and_survives_a_failing_action() -> None:
    """`rov run` waits for its run with its own handlers and puts the old ones back; an action that raises must
    not end the relay, or the next SIGTERM would be lost."""
    import os
    import signal

    from common.session import on_signals

    def old(_s: int, _f: object) -> None:
        pass

    saved = signal.signal(signal.SIGUSR2, old)
    seen: list[int] = []
    got = threading.Event()

    def act(signum: int) -> None:
        seen.append(signum)
        if len(seen) == 1:
            raise RuntimeError("a bug in the first call")
        got.set()

    try:
        restore = on_signals(act, (signal.SIGUSR2,))
        assert signal.getsignal(signal.SIGUSR2) is not old
        os.kill(os.getpid(), signal.SIGUSR2)
        os.kill(os.getpid(), signal.SIGUSR2)
        assert got.wait(2.0), seen
        assert seen == [signal.SIGUSR2, signal.SIGUSR2]
        restore()
        assert signal.getsignal(signal.SIGUSR2) is old
    finally:
        signal.signal(signal.SIGUSR2, saved)


def _realtime_loop(ib: "Inbox", ticks: "object", seen: list, stop: threading.Event) -> threading.Thread:
    import logging
    from types import SimpleNamespace

    from common.session import StepCosts, step_loop

    node = SimpleNamespace(stop=stop, costs=StepCosts(), log=logging.getLogger("test-realtime-loop"))

    def handle(k: int, clock: object) -> None:
        seen.append((k, ib.latest("sensors"), time.monotonic()))
        if len(seen) >= 2:
            stop.set()

    needs = {"clock": 0, "sensors": 0, "ack/frigg": -1}
    th = threading.Thread(target=step_loop, args=(node, ticks, ib, needs, handle, {"clock": ("battery",)}))
    th.start()
    return th


def test_a_realtime_step_waits_briefly_for_its_own_sensors_when_the_tick_overtook_them():
    """Zenoh orders per key only: under load the tick of step k can arrive before its sensors. A real-time peer
    then waits (a share of the tick interval) for them instead of controlling on step k-1's; it never waits for
    a peer's answer (offset -1), and data that does not come costs one bounded wait, not the step."""
    from types import SimpleNamespace

    from common.lockstep import Ticks
    from common.session import REALTIME_WAIT_SHARE

    ib, ticks, seen, stop = Inbox(), Ticks(), [], threading.Event()

    def tick(k: int, published: list[str]) -> None:
        clock = SimpleNamespace(step=k, lockstep=False, final=False, published=published)
        ib.put("clock", k, clock)
        ticks.offer(k, clock)

    th = _realtime_loop(ib, ticks, seen, stop)
    ib.put("sensors", 0, "S0")
    tick(0, ["sensors"])
    time.sleep(0.2)
    ib.put("sensors", 1, "S1")
    t0 = time.monotonic()
    tick(1, ["sensors", "battery"])  # the battery it announces never comes
    th.join(5.0)
    assert [(k, s) for k, s, _ in seen] == [(0, (0, "S0")), (1, (1, "S1"))]
    assert seen[1][2] - t0 <= REALTIME_WAIT_SHARE * 0.2 + 0.1  # bounded by a share of the 0.2 s interval

    ib, ticks, seen, stop = Inbox(), Ticks(), [], threading.Event()
    th = _realtime_loop(ib, ticks, seen, stop)
    ib.put("sensors", 0, "S0")
    tick(0, ["sensors"])
    time.sleep(0.2)
    tick(1, ["sensors"])  # ahead of its sensors
    threading.Timer(0.01, ib.put, ("sensors", 1, "S1")).start()
    th.join(5.0)
    assert [(k, s) for k, s, _ in seen] == [(0, (0, "S0")), (1, (1, "S1"))]  # not step 0's
