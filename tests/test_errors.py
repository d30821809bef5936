"""ecpid.errors: the one-line ConfigError, suggestions and listings."""

import pytest

from ecpid.checks import check_positive, check_positive_int
from ecpid.errors import ConfigError, argument_error, checked, one_of, suggest


def test_config_error_is_one_line_source_key_or_argument_then_message():
    assert str(ConfigError("bad", source="a.toml", key="loops.pan.kp")) == "a.toml: loops.pan.kp: bad"
    assert str(ConfigError("must be > 0", argument="jobs")) == "jobs: must be > 0"
    assert str(ConfigError("plain")) == "plain"
    error = argument_error("jobs", ValueError("jobs must be a positive integer (got 0)"))
    assert (error.argument, error.message) == ("jobs", "must be a positive integer (got 0)")


def test_a_check_of_an_argument_is_a_config_error_naming_it():
    assert checked("jobs", check_positive_int, 3) == 3  # the cleaned value
    with pytest.raises(ConfigError) as info:
        checked("jobs", check_positive_int, 0)
    assert str(info.value) == "jobs: must be a positive integer (got 0)"
    with pytest.raises(ConfigError) as info:  # a value inside another argument
        checked("frame_rate", check_positive, -1.0, argument="recording_options")
    assert str(info.value) == "recording_options: frame_rate must be > 0, got -1.0"


def test_suggestions_and_listings():
    assert suggest("Kp", ["kp", "ki"]) == " (did you mean 'kp'?)"
    assert suggest("zzz", ["kp", "ki"]) == ""
    assert one_of([]) == "none" and one_of(["a"]) == "'a'"
    assert one_of(["c", "a", "b"]) == "'a', 'b' or 'c'"
