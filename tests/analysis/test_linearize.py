"""ecpid.analysis.linearize: finite differences of the plants' one-period maps, checked
against the maps written out by hand and against python-control's ZOH discretisation."""

import math

import control
import numpy as np
import pytest

from ecpid.analysis import linear
from ecpid.analysis.linearize import operating_point
from ecpid.plants import registry
from ecpid.plants.pan_tilt import PARAMETERS, link_inertias

DT = 0.01
K_REF = 2.9 + 1.5 * DT + 3.5 / DT  # the reference law's slope on the pan-tilt


def _ideal_pan_tilt(order):
    plant = registry.make_plant("pan_tilt", backend="ideal", integrator=order, timestep=DT)
    return operating_point(plant, {"tilt": 0.1}, ["pan_torque", "tilt_torque"], ["pan", "tilt"], 1, DT)


@pytest.mark.parametrize("order", ["semi_implicit", "euler"])
def test_ideal_pan_tilt_is_its_euler_step(order):
    lin = _ideal_pan_tilt(order)
    assert lin.states == ["pan", "tilt", "pan_rate", "tilt_rate"] and lin.removed == []
    for axis, (I, b) in enumerate([(0.3, 0.3), (0.7, 0.7)]):
        a = 1 - DT * b / I
        rows = [axis, axis + 2]
        A = lin.A[np.ix_(rows, rows)]
        expected = [[1, DT * a], [0, a]] if order == "semi_implicit" else [[1, DT], [0, a]]
        np.testing.assert_allclose(A, expected, atol=1e-9)  # the twin is linear: FD is exact to rounding
        np.testing.assert_allclose(lin.B[rows, axis], [DT * DT / I if order == "semi_implicit" else 0.0, DT / I],
                                   atol=1e-9)
    assert np.abs(lin.u0).max() == 0.0  # no gravity on the twin


def test_ideal_car_drops_the_position_and_keeps_speed_and_heading():
    plant = registry.make_plant("ackermann_car", backend="ideal", integrator="semi_implicit")
    lin = operating_point(plant, {"speed": 15.0}, ["drive", "steer"], ["speed", "heading"], 1, 0.1)
    assert lin.removed == ["x", "y"] and lin.states == ["heading", "speed"]
    m, b, L, v = 2140.0, 0.33, 2.5, 15.0
    assert lin.u0[0] == pytest.approx(b * v * v, rel=1e-9)  # trim: drive balances drag
    np.testing.assert_allclose(lin.A, [[1, 0], [0, 1 - 0.1 * 2 * b * v / m]], atol=1e-9)
    np.testing.assert_allclose(lin.B, [[0, 0.1 * v / L], [0.1 / m, 0]], atol=1e-9)


def _pan_inertia(tilt):
    p = {k: v.default for k, v in PARAMETERS.items()}
    xx, _, zz = link_inertias(p)["tilt"]
    c, s = math.cos(tilt), math.sin(tilt)
    return p["pan_inertia"] / 3 + zz * c * c + xx * s * s + p["tilt_mass"] * p["com_offset"] ** 2 * c * c


def test_mujoco_pan_tilt_is_its_substeps_and_near_the_zoh_map():
    plant = registry.make_plant("pan_tilt")
    lin = operating_point(plant, {"tilt": 0.1}, ["pan_torque", "tilt_torque"], ["pan", "tilt"], 10, DT, settle=0.5)
    assert lin.u0[1] == pytest.approx(2.0 * 9.81 * 0.002 * math.cos(0.1), rel=2e-3)  # gravity trim, m g d cos(tilt)
    I, b, h = _pan_inertia(0.1), 0.3, 0.001
    # implicitfast: damping implicit per 1 ms substep, w+ = (w + h u/I) / (1 + h b/I), q+ = q + h w+.
    sub_A = np.array([[1, h / (1 + h * b / I)], [0, 1 / (1 + h * b / I)]])
    sub_B = np.array([[h * h / I / (1 + h * b / I)], [h / I / (1 + h * b / I)]])
    A10 = np.linalg.matrix_power(sub_A, 10)
    B10 = sum(np.linalg.matrix_power(sub_A, k) for k in range(10)) @ sub_B
    rows = [0, 2]  # pan angle, pan rate
    np.testing.assert_allclose(lin.A[np.ix_(rows, rows)], A10, rtol=1e-6, atol=1e-9)
    np.testing.assert_allclose(lin.B[rows, 0], B10[:, 0], rtol=1e-5)
    zoh = control.c2d(control.ss([[0, 1], [0, -b / I]], [[0], [1 / I]], [[1, 0]], [[0]]), DT, "zoh")
    # Ten substeps approximate the exact ZOH map to O(h): the angle's input entry to 10 %.
    np.testing.assert_allclose(lin.B[rows, 0], np.asarray(zoh.B)[:, 0], rtol=0.1)
    # The reference law's pan loop: MuJoCo's radius lies between the twin's and ZOH's,
    # near ZOH (measured 1.0208 against 1.0240; margin 0.01).
    pan = [linear.static_gain(K_REF)]
    mj = linear.spectral_radius(np.linalg.eigvals(linear.closed_loop(A10, B10, np.array([[1.0, 0.0]]), pan)))
    exact = linear.spectral_radius(np.linalg.eigvals(linear.closed_loop(
        np.asarray(zoh.A), np.asarray(zoh.B), np.asarray(zoh.C), pan)))
    assert 1.0 < mj < exact < mj + 0.01


@pytest.mark.parametrize("tyre_model", ["magic_formula", "contact"])
def test_mujoco_car_period_map_is_a_function_of_its_snapshot(tyre_model):
    # The Magic Formula car's step reads state outside MjData (each patch's forward speed a
    # physics step earlier, its load from the last step's touch sensor); a snapshot holds it,
    # so one period from a restored snapshot is the same whatever ran before, and the
    # finite differences see the plant's own step.
    from ecpid.analysis.linearize import PeriodMap

    plant = registry.make_plant("ackermann_car", {"tyre_model": tyre_model})
    pmap = PeriodMap(plant, ["drive", "steer"], ["speed", "heading"], 50)
    assert len(plant.hidden_state_names) == (4 if tyre_model == "magic_formula" else 0)
    assert pmap.size == 2 * plant.model.nv + plant.model.na + len(plant.hidden_state_names)
    plant.reset(speed=15.0)
    u = np.array([500.0, 0.05])
    pmap.step(u)  # off the reset's level start: the patches' speeds are their own
    snapshot = pmap.save()
    pmap.step(u)
    first = pmap.save()
    pmap.restore(snapshot)
    pmap.step(u + [2000.0, 0.1])  # a different period leaves different patch speeds behind
    pmap.restore(snapshot)
    pmap.step(u)
    np.testing.assert_array_equal(pmap.save(), first)
    np.testing.assert_array_equal(pmap.difference(first, first), np.zeros(pmap.size))
