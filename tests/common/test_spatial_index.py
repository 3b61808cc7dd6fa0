"""common.geometry.DiscIndex against brute-force scans on random worlds, and the scans it replaced in the
VSLAM feed, Verdandi's contacts and A*: the same answers, ties, order and boundaries included."""

from __future__ import annotations

import math
import random

import pytest

from common.geometry import DiscIndex, Obstacle, track_clearance
from common.messages import GroundTruth
from services.frigg_autonomy.pathplan import PathParams, plan_path
from services.verdandi_sim.dynamics import State, resolve_contacts
from services.vslam_obstacles.feed import _closest


def _brute(discs: list[tuple[float, float, float]], n: float, e: float, reach: float) -> list[int]:
    """Every disc whose outline comes within ``reach`` of the point (the set the index must contain)."""
    return [i for i, (dn, de, r) in enumerate(discs) if math.hypot(n - dn, e - de) <= r + reach]


def _world(rng: random.Random, k: int, span: float) -> list[tuple[float, float, float]]:
    sizes = [0.0, 0.01, 0.5, 1.0, 2.0, 7.3, 40.0, 300.0]
    return [(rng.uniform(-span, span), rng.uniform(-span, span), rng.choice(sizes)) for _ in range(k)]


@pytest.mark.parametrize("cell", [0.5, 8.0, 100.0])
def test_near_is_a_sorted_superset_of_the_discs_within_reach(cell: float) -> None:
    rng = random.Random(11)
    discs = _world(rng, 600, 200.0)
    index = DiscIndex(discs, cell)
    for _ in range(1500):
        n, e, reach = rng.uniform(-250, 250), rng.uniform(-250, 250), rng.choice([0.0, 0.3, 5.0, 60.0])
        got = index.near(n, e, reach)
        assert got == sorted(set(got)), "ascending and each disc once"
        assert set(_brute(discs, n, e, reach)) <= set(got)


def test_near_does_not_read_the_whole_world() -> None:
    """The point of the index: a query among 4,000 far-spread obstacles returns a handful."""
    rng = random.Random(5)
    discs = [(rng.uniform(-1000, 1000), rng.uniform(-1000, 1000), rng.uniform(0.25, 1.5)) for _ in range(4000)]
    index = DiscIndex(discs)
    sizes = [len(index.near(rng.uniform(-1000, 1000), rng.uniform(-1000, 1000), 5.0)) for _ in range(200)]
    assert max(sizes) < 40


def test_boundaries_cell_borders_and_absurd_values() -> None:
    # exactly on the outline (a hit for a <= test), on cell borders of every level, and far-off coordinates
    discs = [(4.0, -4.0, 4.0), (8.0, 8.0, 0.0), (1e300, -1e300, 1e-300), (-16.0, 16.0, 16.0)]
    index = DiscIndex(discs, cell_m=8.0)
    assert 0 in index.near(0.0, -4.0, 0.0) and 0 in index.near(8.0, -4.0, 0.0)
    assert 0 in index.near(12.0, -4.0, 4.0)
    assert 1 in index.near(8.0, 8.0, 0.0) and 1 in index.near(0.0, 8.0, 8.0)
    assert 2 in index.near(1e300, -1e300, 0.0)
    assert 3 in index.near(-32.0, 16.0, 0.0) and 3 in index.near(-16.0, 40.0, 8.0)
    assert index.near(100.0, 100.0, 1.0) == []


def test_non_finite_values_leave_the_answer_to_the_exact_test() -> None:
    index = DiscIndex([(0.0, 0.0, 1.0), (math.nan, 0.0, 1.0), (5.0, math.inf, 1.0)])
    assert index.near(100.0, 100.0, 1.0) == [1, 2]  # a disc with a non-finite centre is always a candidate
    assert index.near(math.nan, 0.0, 1.0) == [0, 1, 2]  # a non-finite query gets every disc
    assert index.near(0.0, 0.0, math.inf) == [0, 1, 2]
    with pytest.raises(ValueError, match="cell_m"):
        DiscIndex([], cell_m=0.0)


def _truth(n: float, e: float, d: float) -> GroundTruth:
    """The fields the feed reads (built unvalidated: a NaN position is one of the cases)."""
    return GroundTruth.model_construct(step=0, t_s=0.0, north=n, east=e, depth=d)


def test_feed_closest_in_range_is_the_scans_answer_ties_included() -> None:
    rng = random.Random(2)
    obs = [
        Obstacle(rng.uniform(-40, 40), rng.uniform(-40, 40), rng.uniform(0, 20), rng.choice([0.5, 1.0, 2.0, 12.0]), i)
        for i in range(500)
    ]
    # two obstacles at exactly the same distance: the first in list order wins, with and without the index
    obs += [Obstacle(100.0, 0.0, 10.0, 2.0, 500), Obstacle(100.0, 2.0, 10.0, 2.0, 501)]
    index = DiscIndex.of_obstacles(obs)
    points = [(rng.uniform(-50, 50), rng.uniform(-50, 50), rng.uniform(0, 20)) for _ in range(3000)]
    points += [(100.0, 1.0, 10.0), (100.0, 6.0, 10.0), (100.0, 7.0 + 1e-12, 10.0), (math.nan, 0.0, 10.0)]
    for n, e, d in points:
        for range_m in (0.5, 5.0):
            t = _truth(n, e, d)
            assert _closest(t, obs, range_m, index) == _closest(t, obs, range_m)
    assert _closest(_truth(100.0, 1.0, 10.0), obs, 5.0, index)[1].id == 500  # type: ignore[index]


def test_contacts_are_the_scans_including_chains_of_pushes() -> None:
    """Overlapping obstacles push the hull from one into the next: the index must test the later ones from
    the pushed position, as the scan does."""
    rng = random.Random(9)
    obs = [
        (i, rng.uniform(-6, 6), rng.uniform(-6, 6), rng.uniform(8, 12), rng.choice([0.4, 1.0, 2.5, 6.0]))
        for i in range(80)
    ]
    index = DiscIndex([(o[1], o[2], o[4] / 2.0) for o in obs])
    pushed = 0
    for _ in range(4000):
        s = State(rng.uniform(-8, 8), rng.uniform(-8, 8), rng.uniform(7, 13), 0.0, u=0.3, v=-0.1, w=0.2, r=0.05)
        seabed = rng.choice([12.5, 40.0])
        want = resolve_contacts(s, seabed, obs, 0.5)
        assert resolve_contacts(s, seabed, obs, 0.5, index=index) == want
        pushed += sum(c.what == "obstacle" for c in want[1]) > 1
    assert pushed > 50  # the chains were exercised
    # no obstacles at all, and a hull exactly touching one (not a contact: dist == reach)
    s = State(0.0, 0.0, 10.0, 0.0)
    assert resolve_contacts(s, 40.0, [], 0.5, index=DiscIndex([])) == (s, [])
    touch = [(1, 1.5, 0.0, 10.0, 2.0)]
    assert resolve_contacts(s, 40.0, touch, 0.5, index=DiscIndex([(1.5, 0.0, 1.0)])) == resolve_contacts(
        s, 40.0, touch, 0.5
    )


def test_a_star_ignores_obstacles_that_cannot_reach_its_grid() -> None:
    """Far obstacles among the known ones change nothing: not the path, the expansions or the reasons (which
    name obstacles by their index in the caller's list)."""
    rng = random.Random(4)
    near = [Obstacle(rng.uniform(-5, 25), rng.uniform(-5, 25), 10.0, rng.uniform(0.5, 2.0), i) for i in range(25)]
    far = [Obstacle(rng.uniform(200, 900), rng.uniform(-900, 900), 10.0, 2.0, 100 + i) for i in range(1000)]
    mixed = [o for pair in zip(near, far[:25], strict=True) for o in pair] + far[25:]
    p = PathParams()
    for goal in [(20.0, 20.0), (near[3].north, near[3].east), (21.0, -3.0)]:
        a = plan_path((0.0, 0.0), goal, 10.0, near, p)
        b = plan_path((0.0, 0.0), goal, 10.0, mixed, p)
        reason = a.reason
        for i in range(25):  # near[i] is mixed[2 * i]
            reason = reason.replace(f"obstacle {i} ", f"obstacle #{2 * i} ")
        assert (b.ok, b.waypoints, b.expanded, b.length_m) == (a.ok, a.waypoints, a.expanded, a.length_m)
        assert b.reason == reason.replace("#", "")


def _clearance_brute(track: list[tuple[float, float, float, float]], spheres: list[tuple[float, ...]]) -> float:
    """The monitor's former figure: every sphere against every row from its ``since`` on, in numpy."""
    import numpy as np

    tr, best = np.asarray(sorted(track)), math.inf
    for n, e, d, r, since in spheres:
        rows = tr[tr[:, 0] + 1e-9 >= since]
        if len(rows):
            best = min(best, float((np.sqrt(((rows[:, 1:] - (n, e, d)) ** 2).sum(axis=1)) - r).min()))
    return best


@pytest.mark.parametrize("seed", range(6))
def test_track_clearance_is_the_brute_force_figure_exactly(seed: int) -> None:
    rng = random.Random(seed)
    t, n, e, d, track = 0.0, 0.0, 0.0, 5.0, []
    for _ in range(rng.choice([1, 7, 255, 256, 257, 3000])):  # segment edges included
        t, n, e, d = t + 0.1, n + rng.uniform(-0.3, 0.5), e + rng.uniform(-0.4, 0.4), d + rng.uniform(-0.1, 0.1)
        track.append((round(t, 9), n, e, d))
    span = 60.0 if seed % 2 else 600.0
    spheres = [(rng.uniform(-span, span), rng.uniform(-span, span), rng.uniform(0, 20), rng.choice([0.0, 0.5, 3.0]),
                rng.choice([0.0, 0.0, rng.uniform(0, t + 5)])) for _ in range(rng.choice([1, 40, 4000]))]  # fmt: skip
    spheres.append((n + 0.2, e, d, 1.0, t))  # one that appears at the last row and is inside the vehicle's path
    assert track_clearance(sorted(track), spheres) == _clearance_brute(track, spheres)
    assert track_clearance(sorted(track), [s for s in spheres if s[4] > t + 1]) == math.inf  # none counts yet


def test_track_clearance_with_non_finite_input_is_the_scans_answer() -> None:
    track = [(0.1, 0.0, 0.0, 5.0), (0.2, math.nan, 0.0, 5.0), (0.3, 2.0, 0.0, 5.0)]
    spheres = [(3.0, 0.0, 5.0, 0.5, 0.0), (10.0, 0.0, 5.0, 0.5, 0.25)]
    assert track_clearance(track, spheres) == _clearance_brute(track, spheres) == 7.5
    assert track_clearance([], spheres) == math.inf and track_clearance(track, []) == math.inf
