"""Physics of Verdandi's 4-DOF model against hand-worked numbers (Minerva, vehicle-parameters.md)."""

import math

import pytest

from common.scenario import load_scenario
from common.vehicle import load_vehicle
from services.verdandi_sim.dynamics import Environment, State, plant_params, resolve_contacts, step
from services.verdandi_sim.sim import Simulator
from tests.conftest import TRANSIT_DEMO

V = load_vehicle("minerva")
P = plant_params(V, net_buoyancy_n=0.0)
M11 = 460 + 293  # rigid-body plus added mass in surge


def run(s: State, rpm: tuple[float, ...], seconds: float, env: Environment | None = None, p=P, dt=0.01) -> State:
    for _ in range(round(seconds / dt)):
        s = step(s, rpm, env or Environment(), p, dt)
    return s


def test_steady_surge_speed_balances_damping():
    # 0.3 m/s needs X = 29*0.3 + 292*0.3^2 = 34.98 N, shared by the forward pair (0.985 each, k = 0.42)
    f_each = (29 * 0.3 + 292 * 0.09) / (2 * 0.985)
    rpm = 60 * math.sqrt(f_each / 0.42)
    s = run(State(0, 0, 10, 0), (0, 0, 0, rpm, rpm), 120)
    assert s.u == pytest.approx(0.3, abs=1e-3)
    assert abs(s.v) < 1e-6 and abs(s.r) < 1e-6  # the pair's sway and yaw cancel


def test_free_decay_follows_linear_plus_quadratic_damping():
    a, b, u0, t = 29 / M11, 292 / M11, 0.5, 20.0
    exact = a * u0 * math.exp(-a * t) / (a + b * u0 * (1 - math.exp(-a * t)))
    s = run(State(0, 0, 10, 0, u=u0), (0,) * 5, t)
    assert s.u == pytest.approx(exact, rel=1e-4)
    assert s.north == pytest.approx(math.log(1 + b * u0 * (1 - math.exp(-a * t)) / a) / b, rel=1e-4)


def test_net_buoyancy_gives_terminal_rise_rate():
    p = plant_params(V, net_buoyancy_n=5.0)
    w_exact = (-254 + math.sqrt(254**2 + 4 * 635 * 5)) / (2 * 635)  # 254 w + 635 w^2 = 5
    s = run(State(0, 0, 20, 0), (0,) * 5, 60, p=p)
    assert -s.w == pytest.approx(w_exact, rel=1e-3)
    assert s.depth < 20


def test_current_carries_an_unpowered_vehicle():
    s = run(State(0, 0, 10, 0), (0,) * 5, 200, env=Environment(current_n=0.2))
    assert s.u == pytest.approx(0.2, abs=1e-3)


def test_surface_is_a_boundary():
    s = run(State(0, 0, 0.05, 0, w=-0.3), (0,) * 5, 5, p=plant_params(V, net_buoyancy_n=20.0))
    assert s.depth == 0.0 and s.w >= 0.0


def test_thruster_lag_is_first_order():
    s = step(State(0, 0, 10, 0), (0, 0, 0, 1000, 1000), Environment(), P, 0.2)  # one time constant
    assert s.rpm[3] == pytest.approx(1000 * (1 - math.exp(-1)), rel=1e-9)
    s = step(State(0, 0, 10, 0), (0, 0, 0, 9000, -9000), Environment(), P, 100.0)
    assert s.rpm[3] == pytest.approx(1500) and s.rpm[4] == pytest.approx(-1500)  # saturated at max_rpm


def test_obstacle_contact_stops_the_vehicle_on_its_surface():
    s = State(0, 0, 10, 0, u=0.3)
    obs = [(7, 1.0, 0.0, 10.0, 1.0)]
    s2, contacts = resolve_contacts(s, 40.0, obs, 0.8)
    assert [c.obstacle_id for c in contacts] == [7]
    assert math.dist((s2.north, s2.east, s2.depth), (1.0, 0.0, 10.0)) == pytest.approx(0.5 + 0.8)
    assert s2.u == 0.0
    far = State(-5, 0, 10, 0, u=0.3)
    assert resolve_contacts(far, 40.0, obs, 0.8) == (far, [])


def test_seabed_contact():
    s2, contacts = resolve_contacts(State(0, 0, 39.5, 0, w=0.2), 40.0, [], 0.8)
    assert contacts[0].what == "seabed" and s2.depth == pytest.approx(39.2) and s2.w == 0.0


def test_simulator_is_deterministic_for_a_seed():
    sc = load_scenario(TRANSIT_DEMO)

    def trace(seed: int) -> list[str]:
        sim = Simulator(sc.model_copy(update={"seed": seed}), V)
        out = []
        for _ in range(20):
            sens, truth = sim.outputs()
            out.append(sens.model_dump_json() + truth.model_dump_json())
            sim.advance((0, 100, 100, 200, 200))
        return out

    assert trace(1) == trace(1)
    assert trace(1) != trace(2)
