"""What the studies' end-to-end tests share: the one-loop pan step their claims files use."""

import pytest

#: One loop keeps the linear analysis (margins) cheap.
PAN_ONLY = '''
name = "pan_only"
description = "a pan step for the studies' end-to-end tests"
model = "pan_tilt"
duration = 2.0
seed = 0
[physics]
control_period = 0.01
[loops.pan]
measure = "pan"
actuator = "pan_torque"
setpoint = { type = "steps", initial = 0.0, times = [0.1], values = [0.5] }
gains = { kp = 2.9, ki = 1.5, kd = 3.5 }
'''


@pytest.fixture(scope="session")
def pan_only():
    """``pan_only(head="", tail="")``: the text of ``pan_only.toml`` with ``head`` before
    it (e.g. an ``extends`` line) and ``tail`` after it (e.g. controller tables)."""
    return lambda head="", tail="": head + PAN_ONLY + tail
