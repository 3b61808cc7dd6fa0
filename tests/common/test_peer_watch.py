"""The pure parts of the peer watcher (issue 13), with an invented clock: presence from tokens and heartbeats,
when Verdandi's tick is overdue, the plausibility of ticks and stepped inputs, and the inbox reset of a
restart."""

from __future__ import annotations

import threading
import time

import pytest

from common.lockstep import (
    CLOCK_WINDOW,
    ClockWatch,
    Inbox,
    PeerWatch,
    TickGate,
    Ticks,
    TickVerdict,
    step_too_far,
)

PEERS = ("njord", "frigg", "vslam")

# ---------------------------------------------------------------- presence


def test_start_up_is_no_fault_and_a_token_loss_is_an_edge_at_once():
    w = PeerWatch(["njord", "frigg"], heartbeat_s=1.0)
    assert w.token("njord", True, 0.0) == []  # first appearance: no news
    assert w.poll(100.0) == []  # never acked: its silence is not watched
    w.beat("njord", 100.5, ack=True)
    [e] = w.token("njord", False, 100.6)
    assert (e.service, e.alive, e.clean) == ("njord", False, False)
    assert "token" in e.why and e.detected_after_s == pytest.approx(0.1)
    assert w.lost() == ["njord"] and w.poll(200.0) == []  # reported once
    [back] = w.token("njord", True, 201.0)
    assert back.alive and w.lost() == []
    assert w.token("frigg", False, 1.0) == []  # never up: no loss to report


def test_heartbeat_loses_a_silent_service_once_and_its_next_sample_brings_it_back():
    w = PeerWatch(["frigg"], heartbeat_s=1.0)
    w.token("frigg", True, 0.0)
    w.beat("frigg", 0.0, ack=True)
    assert w.poll(0.9) == [] and w.poll(1.0) == []
    [e] = w.poll(1.05)
    assert not e.alive and e.why == "silent for 1.1 s" and e.detected_after_s == pytest.approx(1.05)
    assert w.poll(5.0) == []
    [b] = w.beat("frigg", 5.1)
    assert b.alive and b.why == "back"


def test_lockstep_has_no_heartbeat_and_disarm_silences_it():
    w = PeerWatch(["frigg"], heartbeat_s=None)
    w.token("frigg", True, 0.0)
    w.beat("frigg", 0.0, ack=True)
    assert w.poll(1e6) == []  # in lockstep silence is a peer computing: only the token counts
    w.heartbeat_s = 1.0
    w.beat("frigg", 10.0, ack=True)
    w.disarm()  # the run ended: everybody falls silent
    assert w.poll(100.0) == []


def test_a_new_process_starts_its_heartbeat_afresh_and_a_clean_stop_is_marked():
    w = PeerWatch(["frigg"], heartbeat_s=1.0)
    w.token("frigg", True, 0.0)
    w.beat("frigg", 0.0, ack=True)
    w.poll(2.0)  # lost by silence (hung)
    w.token("frigg", False, 3.0)  # killed
    assert w.token("frigg", True, 4.0)[0].alive  # restarted: up at once, not silent since 0.0
    assert w.poll(4.9) == []
    w.beat("frigg", 5.0, ack=True)
    w.leaving("frigg")  # its last word
    [e] = w.token("frigg", False, 5.1)
    assert e.clean


# ---------------------------------------------------------------- the clock


def test_lockstep_tick_is_owed_from_our_ack_unless_verdandi_says_it_waits():
    c = ClockWatch(1.0)
    assert c.overdue(100.0) is None and not c.ask_due(100.0)  # unarmed before the first tick
    c.tick(5, True, 0.0)
    assert c.owed_since() is None and c.overdue(60.0) is None  # we are computing step 5: nothing is owed
    assert not c.ask_due(60.0)
    c.ack(5, 0.1)
    assert c.owed_since() == 0.1
    assert not c.ask_due(0.3)  # under ASK_SHARE of the timeout: no question yet
    assert c.ask_due(0.6) and not c.ask_due(0.7)  # asked once, then not again before another share
    c.waiting(5, 0.62)  # Verdandi: still waiting for Frigg's ack of step 5
    assert c.owed_since() == 0.62 and c.overdue(1.5) is None
    c.ack(5, 0.9)  # a re-published ack does not move the moment
    assert c.owed_since() == 0.62
    for t in range(1, 60):  # Frigg computing for a minute, Verdandi answering: legitimate
        now = 0.62 + t * 0.45
        if c.ask_due(now):
            c.waiting(5, now)
        assert c.overdue(now) is None, now
    # Verdandi stops answering (hung): the alarm one timeout after its last answer
    last = c.owed_since()
    assert last is not None and c.overdue(last + 0.9) is None and c.overdue(last + 1.2) == pytest.approx(1.2)
    c.waiting(4, last + 1.3)  # an answer about an older step says nothing about this one
    assert c.owed_since() == last
    c.tick(6, True, last + 2.0)
    assert c.owed_since() is None  # a new step: ours to compute
    c.ack(6, last + 2.1)
    assert c.owed_since() == last + 2.1  # a "waiting" of step 5 does not carry over
    c.tick(7, True, last + 3.0, final=True)
    c.ack(7, last + 3.0)
    assert c.overdue(1e6) is None and not c.ask_due(1e6)  # after the final tick nothing is due


def test_real_time_never_asks_verdandi():
    c = ClockWatch(1.0)
    c.tick(0, False, 0.0)
    c.ack(0, 0.01)
    assert not c.ask_due(0.9) and c.overdue(1.2) == pytest.approx(1.2)


def test_real_time_tick_is_due_every_period_with_at_least_three_periods():
    c = ClockWatch(1.0)
    for k in range(20):  # a slow real-time factor: one tick every 0.5 s
        c.tick(k, False, k * 0.5)
    assert c.overdue(9.5 + 1.2) is None  # 1.2 s < 3 periods
    assert c.overdue(9.5 + 1.6) == pytest.approx(1.6)
    c.restart()
    assert c.overdue(100.0) is None


# ---------------------------------------------------------------- ticks


def test_gate_steps_window_replays_and_identity():
    g = TickGate()
    assert g.judge(0, "A", {"A"}) == (TickVerdict.NEW, "")
    g.accept(0, "A")
    assert g.judge(1, "A", {"A"})[0] is TickVerdict.NEW
    assert g.judge(0, "A", {"A"})[0] is TickVerdict.REPLAY
    g.accept(10, "A")
    v, why = g.judge(10 + CLOCK_WINDOW + 1, "A", {"A"})
    assert v is TickVerdict.STRAY and "more than" in why
    v, why = g.judge(3, "A", {"A"})
    assert v is TickVerdict.STRAY and "before the last tick" in why
    v, why = g.judge(11, None, {"A"})
    assert v is TickVerdict.STRAY and "(no identity)" in why
    assert g.judge(11, "B", {"A"})[0] is TickVerdict.STRAY  # another session: not the Verdandi followed
    assert g.judge(11, "A", {"A"})[0] is TickVerdict.NEW  # the stray ones changed nothing
    assert g.judge(10 + CLOCK_WINDOW, "A", {"A"})[0] is TickVerdict.NEW


def test_gate_sees_a_restart_by_session_or_reborn_token():
    g = TickGate()
    g.accept(500, "A")
    assert g.judge(0, "B", {"B"})[0] is TickVerdict.RESTART  # Verdandi's new identity
    g2 = TickGate()
    g2.accept(500, None)  # no identity known (a stand-in Verdandi)
    assert g2.judge(0, None)[0] is TickVerdict.RESTART
    assert g2.judge(7, None)[0] is TickVerdict.STRAY
    g2.reborn()  # its token went and came back: whatever comes next is a new run
    assert g2.judge(7, None)[0] is TickVerdict.RESTART
    g2.accept(7, None)
    assert g2.judge(7, None)[0] is TickVerdict.REPLAY
    g3 = TickGate()
    g3.reborn()  # before any tick it means nothing
    assert g3.judge(3, None)[0] is TickVerdict.NEW


def test_data_window():
    assert not step_too_far(10**9, None)  # no tick yet: no judgement
    assert not step_too_far(13, 10, 3) and step_too_far(14, 10, 3)
    assert not step_too_far(10 + CLOCK_WINDOW, 10) and step_too_far(11 + CLOCK_WINDOW, 10)
    assert not step_too_far(0, 500)  # a new run's data, before its first tick


def test_ticks_keep_the_newest_and_replays_and_restarts():
    t = Ticks()
    assert t.next(0.01) is None
    t.offer(1, "c1")
    t.offer(2, "c2", restart=True)
    t.offer(3, "c3")  # real time: older ticks are skipped, but a restart among them is not forgotten
    assert t.restart_pending()
    t.replay()
    assert t.next(0.01)[0] == "replay"
    assert t.next(0.01) == ("tick", 3, "c3", True)
    assert t.next(0.01) is None
    threading.Timer(0.05, t.offer, (4, "c4")).start()
    t0 = time.monotonic()
    assert t.next(2.0) == ("tick", 4, "c4", False) and time.monotonic() - t0 < 1.0


def test_inbox_reset_forgets_the_old_run_but_keeps_the_new_runs_first_data():
    ib = Inbox()
    for k in range(495, 501):
        ib.put("sensors", k, f"old{k}")
    ib.put("sensors", 0, "old0")
    cut = time.monotonic()
    time.sleep(0.002)
    ib.put("ack/frigg", 500, "late old ack")  # an old peer's answer, after the old run's last tick
    ib.put("sensors", 0, "new0")  # the new run's data, before its first tick
    assert ib.reset(cut, 0) == 7  # six old sensors and the late ack; old0 was overwritten by new0
    assert ib.get("sensors", 0) == "new0" and ib.latest("sensors") == (0, "new0")
    assert ib.latest("ack/frigg") is None


def test_gate_same_session_after_a_token_flap_is_no_restart():
    g = TickGate()
    g.accept(500, "A")
    g.reborn()  # the router restarted: Verdandi's token went and came back, its session is the same
    assert g.judge(501, "A", {"A"})[0] is TickVerdict.NEW
    assert g.judge(500, "A", {"A"})[0] is TickVerdict.REPLAY


def test_each_service_watches_the_services_it_reads():
    from common.service_runner import watched_services
    from services.frigg_autonomy.__main__ import FriggService
    from services.njord_control.__main__ import Njord
    from services.verdandi_sim.__main__ import Verdandi
    from services.vslam_obstacles.__main__ import VslamFeed

    assert set(watched_services(Verdandi)) == set(PEERS)
    assert set(watched_services(Njord)) == {"verdandi", "frigg"}  # not itself (its manual topic)
    assert set(watched_services(FriggService)) == {"verdandi", "njord", "vslam"}
    assert watched_services(VslamFeed) == ("verdandi",)
