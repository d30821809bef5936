"""PID and MLP.load, pinned where mutation testing found them unwatched: the exact message
naming each bad PID option, tracking_time at exactly dt, the default tracking time when
kp or ki is 0, limits that meet in a single point, the preset kept on the controller,
clamping with a derivative term at both limits and mixed banks bit for bit, and policy
files that hold pickled objects or are no archive at all."""

import math
import re

import numpy as np
import pytest

from ecpid.controllers import PID
from ecpid.controllers.policy import FORMAT, MLP


def message(**kwargs) -> str:
    """The one-line message PID refuses these arguments with (defaults: a valid PID)."""
    args = dict(kp=1.0, ki=1.0, kd=0.1, dt=0.01) | kwargs
    with pytest.raises(ValueError) as info:
        PID(args.pop("kp"), args.pop("ki"), args.pop("kd"), **args)
    return str(info.value)


# --- option validation: the message names the field -------------------------------------------


@pytest.mark.parametrize("kwargs, expected", [
    (dict(kp="x"), "kp must be a number, got 'x'"),
    (dict(ki=math.nan), "ki must be finite, got nan"),
    (dict(kd=math.inf), "kd must be finite, got inf"),
    (dict(dt=-0.5), "dt must be > 0, got -0.5"),
    # a number that is not finite (no string: strings other than "auto" have their own message)
    (dict(derivative_filter=math.nan), "derivative_filter must be finite, got nan"),
    (dict(derivative_filter=[1.0]), "derivative_filter must be a number, got [1.0]"),
    (dict(tracking_time=-1.0), "tracking_time must be > 0, got -1.0"),
    (dict(use_actuator_limits="yes"), "use_actuator_limits must be true or false, got 'yes'"),
    (dict(bumpless=1), "bumpless must be true or false, got 1"),
    (dict(output_limits=(1.0, -1.0)), "output_limits must satisfy low < high, got (1.0, -1.0)"),
])
def test_a_bad_option_is_refused_with_exactly_its_message(kwargs, expected):
    """Each bad argument: exactly the one-line message that names it."""
    assert message(**kwargs) == expected


def test_tracking_time_equal_to_dt_is_accepted_and_below_it_refused():
    """Tt >= dt is the documented rule: Tt == dt is kept as given, Tt < dt refused."""
    dt = 0.01
    pid = PID(1.0, 1.0, 0.0, dt=dt, anti_windup="back_calculation", tracking_time=dt)
    assert pid.tracking_time == dt
    assert message(dt=dt, tracking_time=0.005) == f"tracking_time must be >= dt ({dt} s), got 0.005"


def test_preset_is_kept_on_the_controller():
    """The preset named is the one the controller reports (attribute and repr)."""
    pid = PID(1.0, 2.0, 0.5, dt=0.01, preset="fair")
    assert pid.preset == "fair"
    assert repr(pid) == "PID(kp=1.0, ki=2.0, kd=0.5, dt=0.01, preset='fair')"


# --- default tracking time: max(sqrt(Ti Td), dt), Ti alone when kd = 0, dt when kp or ki is 0 ----


@pytest.mark.parametrize("kp, ki, kd", [
    (1.0, 2.0, 0.0),   # kp == 1 (not 0): Ti = kp/ki = 0.5 applies
    (1.0, 4.0, 0.36),  # kp == 1 with kd: sqrt(Ti Td) = sqrt(kd/ki) = 0.3
    (0.0, 1.0, 4.0),   # kp == 0: no Ti, so dt (sqrt(kd/ki) = 2 would be wrong)
    (2.0, 0.0, 1.0),   # ki == 0: no integral, so dt
])
def test_default_tracking_time_follows_its_documented_rule(kp, ki, kd):
    """Tt = dt when kp or ki is 0, else max(sqrt(Ti Td), dt) with Ti = kp/ki, Td = kd/kp
    (Ti alone when kd = 0) — computed here from the formula, not from the code."""
    dt = 0.01
    if kp == 0.0 or ki == 0.0:
        expected = dt
    else:
        ti = kp / ki
        expected = max(math.sqrt(ti * (kd / kp)) if kd > 0.0 else ti, dt)
    assert PID(kp, ki, kd, dt=dt).tracking_time == pytest.approx(expected, rel=1e-15)


# --- limits that meet in one point ------------------------------------------------------------


def test_output_and_actuator_limits_touching_in_one_point_are_refused():
    """Intersection [1, 1] is empty for u (low < high is required): refused, naming both."""
    pid = PID(1.0, 1.0, 0.0, dt=0.01, output_limits=(1.0, 2.0), use_actuator_limits=True)
    with pytest.raises(ValueError) as info:
        pid.set_actuator_limits(0.0, 1.0)
    assert str(info.value) == ("output_limits (1.0, 2.0) do not overlap the actuator limits "
                               "(0.0, 1.0)")
    # A real overlap is taken as the intersection.
    pid.set_actuator_limits(0.0, 1.5)
    assert pid.limits == (1.0, 1.5)


# --- PIDBank._saturate ---------------------------------------------------------------------------


@pytest.mark.parametrize("side", [1.0, -1.0])
def test_clamping_with_a_derivative_holds_the_integral_at_limit_minus_p_minus_d(side):
    """Clamping lane saturated at either limit with d != 0: u is the limit and i is
    exactly limit - p - d, as a plain scalar re-computation gives."""
    kp, ki, kd, dt, limit = 0.1, 5.0, 0.02, 0.01, 1.0
    pid = PID(kp, ki, kd, dt=dt, anti_windup="clamping", output_limits=(-limit, limit))
    integral, prev = 0.0, 0.0
    saturated = 0
    for k in range(60):
        s, y = side * 8.0, side * 0.02 * math.sin(k)  # wobbling y: d changes sign and size
        u = pid.update(s, y)
        # Scalar re-computation (textbook: derivative on error, no filter).
        e = s - y
        d = kd / dt * (e - prev)
        prev = e
        p = kp * e
        i = integral + ki * dt * e
        v = p + i + d
        if v > limit and i > integral:
            i = max(integral, limit - p - d)
        if v < -limit and i < integral:
            i = min(integral, -limit - p - d)
        integral = i
        expected_u = min(max(p + i + d, -limit), limit)
        assert (u, *pid.signals.tolist()) == (expected_u, p, i, d)
        if abs(v) > limit:
            saturated += 1
            assert u == side * limit
    assert saturated > 40  # the clamp (with d != 0) was exercised, not bypassed


def test_back_calculation_and_clamping_lanes_in_one_bank_match_each_pid_alone():
    """Mixed bank (clamping, back-calculation, none; both limits hit): every lane's u and
    signals are those of its PID alone, bit for bit."""
    def lanes():
        return [PID(2.0, 4.0, 0.05, dt=0.01, anti_windup="clamping", output_limits=(-0.8, 0.7)),
                PID(2.0, 4.0, 0.05, dt=0.01, anti_windup="back_calculation", tracking_time=0.05,
                    output_limits=(-0.8, 0.7)),
                PID(1.0, 3.0, 0.02, dt=0.01, anti_windup="back_calculation",
                    output_limits=(-0.6, 0.9)),
                PID(0.5, 1.0, 0.0, dt=0.01, preset="fair", output_limits=(-0.5, 0.5))]
    alone, bank = lanes(), PID.bank(lanes())
    k = np.arange(200)
    setpoints = np.stack([np.sin(k / 15.0 + j) for j in range(4)], axis=1)
    measurements = 0.1 * np.cos(k / 7.0)[:, None] * np.ones(4)
    hit = set()
    for s, y in zip(setpoints, measurements):
        u = bank.update(s, y)
        for j, pid in enumerate(alone):
            single = pid.update(float(s[j]), float(y[j]))
            assert np.array([u[j]]).tobytes() == np.array([single]).tobytes(), j
            assert bank.signals[j].tobytes() == pid.signals.tobytes(), j
            if single in pid.limits:
                hit.add((j, single))
    assert {(0, 0.7), (0, -0.8), (1, 0.7), (1, -0.8)} <= hit  # both limits, both laws


# --- MLP.load: hostile and foreign files ---------------------------------------------------------


def test_a_policy_file_holding_a_pickled_object_is_refused_unopened(tmp_path):
    """An object array (a pickle inside the .npz) is refused with the documented message
    and its pickle never runs: allow_pickle stays off."""
    path = tmp_path / "p.npz"
    # A pickle that, if unpickled, would write a file: the test sees whether it ran.
    marker = tmp_path / "unpickled"
    hostile = np.empty(1, dtype=object)
    hostile[0] = _Trap(str(marker))
    with path.open("wb") as file:
        np.savez(file, format=np.array(FORMAT), loops=hostile)
    with pytest.raises(ValueError) as info:
        MLP.load(path)
    assert str(info.value) == (f"{path}: not a policy file of plain arrays: "
                               "Object arrays cannot be loaded when allow_pickle=False")
    assert not marker.exists()


class _Trap:
    """Unpickling it creates the file at ``path``."""

    def __init__(self, path):
        self.path = path

    def __reduce__(self):
        return (open, (self.path, "w"))


def test_a_file_that_is_no_archive_gets_the_not_a_policy_file_message(tmp_path):
    """A text file, and a path that is a folder: each refused with its exact message."""
    text = tmp_path / "p.npz"
    text.write_text("not an archive\n")
    with pytest.raises(ValueError) as info:
        MLP.load(text)
    assert str(info.value) == f"{text}: not a policy file (an .npz archive, numpy.savez)"
    # A folder passes the is_file() test; opening it fails with the OS's own error.
    folder = tmp_path / "folder.npz"
    folder.mkdir()
    with pytest.raises(OSError) as os_error:
        open(folder, "rb")
    with pytest.raises(ValueError, match=re.escape(
            f"{folder}: not a policy file (.npz archive): {os_error.value}") + "$"):
        MLP.load(folder)
