"""sim.twin: the rig's latency in the simulated station (frames 1-3 periods old, a lag)."""

import math

import numpy as np
from pydrake.systems.sensors import ImageRgba8U

from drake_rodservo.sim.twin import CommandLag, FrameDelay


def _image(value: int) -> ImageRgba8U:
    image = ImageRgba8U(4, 3)
    image.mutable_data[:] = value
    return image


def test_frames_arrive_one_to_three_periods_old_and_never_run_backwards():
    T = 1 / 30
    delay = FrameDelay(T, (1, 3), seed=7, width=4, height=3)
    context = delay.CreateDefaultContext()
    port = delay.GetOutputPort("color_image")
    shown = []
    for k in range(40):
        context.SetTime(k * T)
        delay.image_port.FixValue(context, _image(k))  # frame k shows the number k
        shown.append(int(port.Eval(context).data[0, 0, 0]))
        state = context.Clone().get_mutable_state()
        delay.CalcForcedUnrestrictedUpdate(context, state)  # the periodic update's handler
        context.SetAbstractState(0, state.get_abstract_state(0).get_value())
    ages = [k - s for k, s in enumerate(shown)][4:]
    assert min(ages) >= 1 and max(ages) <= 3 and len(set(ages)) > 1
    assert all(b >= a for a, b in zip(shown, shown[1:], strict=False))  # never backwards
    assert shown[0] == 0  # the first frame: nothing older to give


def test_the_command_lag_is_first_order_at_the_robot_rate():
    lag = CommandLag(np.array([0.5, 0.0]), lag_s=0.1, rate_hz=125.0)
    context = lag.CreateDefaultContext()
    lag.command_port.FixValue(context, [0.51, 0.0])
    for _ in range(13):  # 0.104 s: about one time constant
        context.SetDiscreteState(lag.EvalUniquePeriodicDiscreteUpdate(context))
    x = lag.GetOutputPort("command").Eval(context)
    np.testing.assert_allclose(x[0], 0.51 - 0.01 * math.exp(-13 / 125 / 0.1), atol=1e-12)
    assert x[1] == 0.0
