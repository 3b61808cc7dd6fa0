"""StepInputs (common.service): ``get`` is inlined for speed; it must stay ``get_with_age``'s message."""

from common.lockstep import Inbox
from common.messages import BatteryState, Clock, NavEstimate
from common.service import Input, StepInputs

BATTERY = BatteryState(step=5, t_s=0.5, soc=0.9, low=False, low_threshold=0.2, power_w=0.0)


def nav(k: int) -> NavEstimate:
    return NavEstimate(step=k, t_s=k * 0.1, north=1, east=2, depth=3, heading=0, u=0, v=0, w=0, r=0, quality=1)


def test_step_inputs_get_is_get_with_ages_message_in_lockstep_and_real_time():
    inputs = {"nav": Input("nav", NavEstimate, offset=-1), "battery": Input("battery", BatteryState)}
    inbox = Inbox()
    inbox.put("nav", 4, nav(4))
    inbox.put("battery", 5, BATTERY)
    for lockstep in (True, False):
        x = StepInputs(5, Clock(step=5, t_s=0.5, dt_s=0.1, lockstep=lockstep), inbox, inputs)
        for name in inputs:
            assert x.get(name) is x.get_with_age(name)[0] is not None
    empty = StepInputs(5, Clock(step=5, t_s=0.5, dt_s=0.1, lockstep=False), Inbox(), inputs)
    assert empty.get("nav") is None and empty.get_with_age("nav") == (None, 0)
    assert StepInputs(6, Clock(step=6, t_s=0.6, dt_s=0.1, lockstep=True), inbox, inputs).get("battery") is None
