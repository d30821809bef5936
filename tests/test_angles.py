"""ecpid.angles: the two angle wraps."""

import math

import pytest
from hypothesis import given
from hypothesis import strategies as st

from ecpid.angles import wrap_angle, wrap_to_pi


def test_wrap_angle_maps_into_minus_pi_exclusive_to_pi_inclusive():
    assert wrap_angle(0.0) == 0.0
    assert wrap_angle(math.pi) == math.pi and wrap_angle(-math.pi) == math.pi
    assert wrap_angle(3 * math.pi / 2) == pytest.approx(-math.pi / 2)
    assert wrap_angle(-0.283 - math.pi) == pytest.approx(math.pi - 0.283)


@given(st.floats(-1e4, 1e4))
def test_wrap_angle_keeps_the_angle_modulo_a_turn(angle):
    wrapped = wrap_angle(angle)
    assert -math.pi < wrapped <= math.pi
    turns = (angle - wrapped) / (2 * math.pi)
    assert turns == pytest.approx(round(turns), abs=1e-9)


def test_wrap_to_pi_maps_into_minus_pi_inclusive_to_pi_exclusive():


    assert wrap_to_pi(math.pi) == -math.pi and wrap_to_pi(-math.pi) == -math.pi
    assert wrap_to_pi(3 * math.pi / 2) == pytest.approx(-math.pi / 2)


def test_the_two_wraps_differ_in_the_last_bit_somewhere():
    # Why the car keeps its own convention: swapping them changes chaotic runs
    # (ackermann_paper seed 31, ecpidunn_ref, under MuJoCo).


    values = [0.1 * k + 0.001 for k in range(-200, 200)]
    assert any(wrap_to_pi(v) != wrap_angle(v) for v in values)
