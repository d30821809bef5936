"""ecpid.checks: argument checks that name the argument."""

import math

import numpy as np
import pytest

from ecpid.checks import (check_choice, check_finite, check_folder_name, check_limits, check_positive, check_positive_int, check_seed,
                          check_seeds)


def test_numbers():
    assert check_finite("x", 3) == 3.0 and type(check_finite("x", 3)) is float
    assert check_positive("dt", "0.5") == 0.5
    for bad, message in (("abc", "x must be a number"), (None, "x must be a number"),
                         (math.nan, "x must be finite"), (-math.inf, "x must be finite")):
        with pytest.raises(ValueError, match=f"^{message}"):
            check_finite("x", bad)
    for bad in (0.0, -1.0):
        with pytest.raises(ValueError, match="^dt must be > 0"):
            check_positive("dt", bad)


def test_positive_integers():
    assert check_positive_int("jobs", 4) == 4
    assert type(check_positive_int("jobs", np.int64(2))) is int  # numpy's integers, as an int
    for bad in (0, -1, 1.0, "2", True, np.bool_(True), None):
        with pytest.raises(ValueError, match=r"^jobs must be a positive integer \(got "):
            check_positive_int("jobs", bad)


def test_seeds():
    assert check_seed("seed", 0) == 0 and check_seed("seed", 2**63 - 1) == 2**63 - 1
    assert type(check_seed("seed", np.int64(7))) is int  # numpy's integers, as an int
    for bad in (-1, 2**63, 1.5, True, "3", None):
        with pytest.raises(ValueError, match=r"^seed must be an integer in \[0, 2\*\*63\)"):
            check_seed("seed", bad)


def test_seed_lists():
    assert check_seeds("seeds", range(3)) == [0, 1, 2]
    assert check_seeds("seeds", np.array([4, 7])) == [4, 7]  # numpy's, as ints
    with pytest.raises(ValueError, match=r"^seeds must hold integers in \[0, 2\*\*63\) \(got -1\)$"):
        check_seeds("seeds", [0, -1])
    with pytest.raises(ValueError, match=r"^seeds repeats a seed \(3\)$"):
        check_seeds("seeds", [3, 1, 3])


def test_folder_names():
    assert check_folder_name("name", "pan_tilt-2") == "pan_tilt-2"
    for bad in ("", ".", "..", "a/b", "a\\b"):
        with pytest.raises(ValueError, match=r"^name must be a plain folder name \(got "):
            check_folder_name("name", bad)


def test_limits():
    assert check_limits("limits", None) is None
    assert check_limits("limits", [-1, 2]) == (-1.0, 2.0)
    assert check_limits("limits", (-math.inf, 0.0)) == (-math.inf, 0.0)
    for bad in ((1.0, 1.0), (2.0, 1.0), (0.0, math.nan), 3.0, (1.0, 2.0, 3.0)):
        with pytest.raises(ValueError, match="^limits must"):
            check_limits("limits", bad)


def test_choices():
    assert check_choice("mode", "paper", ("paper", "reference")) == "paper"
    with pytest.raises(ValueError, match="^unknown mode 'papr'; allowed: 'paper', 'reference'$"):
        check_choice("mode", "papr", iter(["paper", "reference"]))
