import math

import msgpack
import pytest

from common.codec import DecodeError, decode, encode
from common.messages import (
    MODELS,
    Ack,
    BatteryState,
    Clock,
    Event,
    FriggGoalReply,
    GroundTruth,
    InjectReply,
    LockstepWait,
    ManualCommand,
    Measurement,
    MissionStatus,
    NavEstimate,
    NjordModeReply,
    NjordStatus,
    ObstacleReport,
    Sensors,
    Setpoint,
    TargetDetection,
    TetherTension,
    ThrusterCommand,
    VslamPose,
    key,
    model_for_key,
)


def _m(v: float, valid: bool = True) -> Measurement:
    return Measurement(value=v, t_s=1.5, valid=valid)


SAMPLES = [
    Sensors(
        step=3,
        t_s=0.3,
        depth=_m(10.0),
        altitude=_m(math.nan, False),
        heading=_m(0.1),
        yaw_rate=_m(0.0),
        north=_m(7036892.0),
        east=_m(570128.0),
        surge=_m(0.2),
        sway=_m(0.0),
    ),
    GroundTruth(
        step=1,
        t_s=0.1,
        north=1,
        east=2,
        depth=3,
        heading=0.5,
        u=0.1,
        v=0,
        w=0,
        r=0,
        speed=0.1,
        altitude=30,
        thrust=[1, 2, 3, 4, 5],
    ),
    Clock(step=7, t_s=0.7, dt_s=0.1, lockstep=True),
    ThrusterCommand(step=2, t_s=0.2, rpm=[100.0, -20.0, 0.0, 3.5, 1500.0], saturated=True),
    NavEstimate(step=2, t_s=0.2, north=1, east=2, depth=3, heading=0, u=0, v=0, w=0, r=0, quality=1.0),
    Setpoint(
        step=4,
        t_s=0.4,
        action="Transit",
        north=1,
        east=2,
        depth=15,
        heading=-3.0,
        surge=0.3,
        layer="reactive",
        behaviour="obstacle_avoidance",
    ),
    MissionStatus(
        step=5,
        t_s=0.5,
        state="running",
        action="Descent",
        layer="deliberative",
        plan=["Launch"],
        plan_index=0,
        north=1,
        east=2,
        depth=3,
    ),
    ObstacleReport(step=6, t_s=0.6, detected=True, north=1, east=2, depth=3, diameter=1.5, obstacle_id=2),
    Ack(service="njord", step=9),
    Event(source="frigg", kind="action_started", t_s=1.0, data={"action": "Launch", "n": 3}),
    TetherTension(step=3, t_s=0.3, tension_n=120.5, alarm=False, alarm_threshold_n=800.0),
    BatteryState(step=3, t_s=0.3, soc=0.8, low=False, low_threshold=0.2, power_w=260.0),
    TargetDetection(step=3, t_s=0.3, sensor="sonar", north=1, east=2, depth=3, std_m=0.5, range_m=12.0, bearing=0.2),
    InjectReply(accepted=True, event="cable_snag", queued_at_step=12),
    LockstepWait(step=12, waiting_for=["ack/frigg"]),
    NjordStatus(step=3, t_s=0.3, mode="autonomy", saturated=True, thruster_saturated=[False, True], quality=0.9),
    ManualCommand(surge=0.2, yaw_rate=-0.05),
    NjordModeReply(ok=True, mode="manual", message="switching at the next step"),
    VslamPose(step=1, t_s=0.1, north=1.0, east=2.0, depth=3.0, heading=0.1, drift_m=0.2),
    FriggGoalReply(accepted=True, request="delete_operation", message="applied at the next step"),
]


def test_every_model_has_a_sample():
    assert {type(s) for s in SAMPLES} == set(MODELS)


@pytest.mark.parametrize("msg", SAMPLES, ids=lambda m: type(m).__name__)
def test_round_trip(msg):
    back = decode(encode(msg), type(msg), "t")
    assert back.model_dump_json() == msg.model_dump_json()  # NaN-safe equality


def test_garbage_payload_names_topic():
    with pytest.raises(DecodeError) as e:
        decode(b"\xc1\xff\x00garbage", Setpoint, "rov/minerva/frigg/setpoint")
    assert "rov/minerva/frigg/setpoint" in str(e.value)
    assert "msgpack" in str(e.value)


def test_non_map_payload():
    with pytest.raises(DecodeError, match="expected a map"):
        decode(msgpack.packb([1, 2, 3]), Clock, "rov/minerva/verdandi/clock")


def test_invalid_field_is_named():
    bad = SAMPLES[5].model_dump()
    bad["surge"] = "fast"
    with pytest.raises(DecodeError) as e:
        decode(msgpack.packb(bad), Setpoint, "rov/minerva/frigg/setpoint")
    assert e.value.field == "surge"
    assert "rov/minerva/frigg/setpoint: field 'surge'" in str(e.value)


def test_nested_field_and_missing_field():
    bad = SAMPLES[0].model_dump()
    bad["depth"]["value"] = "x"
    with pytest.raises(DecodeError) as e:
        decode(msgpack.packb(bad), Sensors, "s")
    assert e.value.field == "depth.value"
    bad = SAMPLES[2].model_dump()
    del bad["dt_s"]
    with pytest.raises(DecodeError) as e:
        decode(msgpack.packb(bad), Clock, "c")
    assert e.value.field == "dt_s"


def test_nan_allowed_in_measurement_but_not_in_commands():
    bad = SAMPLES[5].model_dump()
    bad["north"] = math.nan
    with pytest.raises(DecodeError, match="north"):
        decode(msgpack.packb(bad), Setpoint, "sp")
    bad = SAMPLES[3].model_dump()
    bad["rpm"][0] = math.inf
    with pytest.raises(DecodeError, match=r"rpm\.0"):
        decode(msgpack.packb(bad), ThrusterCommand, "thr")


def test_unknown_field_rejected():
    d = SAMPLES[8].model_dump() | {"extra": 1}
    with pytest.raises(DecodeError, match="extra"):
        decode(msgpack.packb(d), Ack, "ack")


def test_keys():
    assert key(Setpoint) == "rov/minerva/frigg/setpoint"
    assert key(Sensors, "r2") == "rov/r2/verdandi/sensors"
    assert key(Ack, "minerva", "njord") == "rov/minerva/njord/ack"
    with pytest.raises(ValueError):
        key(Ack)
    assert model_for_key("rov/x/njord/ack") is Ack
    assert model_for_key("rov/x/frigg/setpoint") is Setpoint
    assert model_for_key("rov/x/njord/setpoint") is None
    assert model_for_key("rov/x/verdandi/events") is Event
    assert model_for_key("other/x/y/z") is None


# ---------------------------------------------------------------- strict wire validation (issue 11, item 14)


def _clock(**over) -> bytes:
    d = {"step": 3, "t_s": 0.3, "dt_s": 0.1, "lockstep": True, **over}
    return msgpack.packb(d, use_bin_type=True)


@pytest.mark.parametrize(
    ("field", "value"),
    [("step", True), ("step", 3.0), ("step", "3"), ("t_s", "1e3"), ("lockstep", 1), ("lockstep", "true")],
)
def test_wire_values_are_never_coerced(field, value):
    with pytest.raises(DecodeError) as e:
        decode(_clock(**{field: value}), Clock, "rov/minerva/verdandi/clock")
    assert e.value.field == field and str(e.value).startswith("rov/minerva/verdandi/clock: field")


def test_an_integer_is_still_a_number_of_a_float_field():
    assert decode(_clock(t_s=3), Clock).t_s == 3.0


def test_strings_are_not_numbers_in_event_data_either():
    raw = msgpack.packb({"source": "x", "kind": "k", "t_s": "0"}, use_bin_type=True)
    with pytest.raises(DecodeError) as e:
        decode(raw, Event, "ev")
    assert e.value.field == "t_s"


def test_deeply_nested_msgpack_is_a_decode_error():
    raw = b"\x81\xa1a" + b"\x91" * 200_000 + b"\xc0"  # {"a": [[[...[nil]...]]]}
    with pytest.raises(DecodeError):
        decode(raw, Clock, "t")


def test_query_json_is_strict_and_bounded():
    from common.codec import MAX_QUERY_BYTES, decode_json, parse_json
    from common.messages import NjordModeRequest

    assert parse_json(b"", "q") is None and parse_json(b'{"a": [1]}', "q") == {"a": [1]}
    for bad, why in (
        (b"[" * 200_000 + b"]" * 200_000, "exceeds"),
        (b"[" * 50_000 + b"]" * 50_000, "recursion"),
        (b"\xff\xfe{}", "not valid JSON"),
        (b"{", "not valid JSON"),
        (b" " + b"0" * MAX_QUERY_BYTES, "exceeds"),
    ):
        with pytest.raises(DecodeError, match=why):
            parse_json(bad, "rov/minerva/frigg/goal")
    with pytest.raises(DecodeError) as e:
        decode_json(b'{"mode": "manual", "speed": "0.2"}', NjordModeRequest, "mode")
    assert e.value.field == "speed"
