"""ecpid.errors: the one-line ConfigError, suggestions and listings."""

from ecpid.errors import ConfigError, argument_error, one_of, suggest


def test_config_error_is_one_line_source_key_or_argument_then_message():
    assert str(ConfigError("bad", source="a.toml", key="loops.pan.kp")) == "a.toml: loops.pan.kp: bad"
    assert str(ConfigError("must be > 0", argument="jobs")) == "jobs: must be > 0"
    assert str(ConfigError("plain")) == "plain"
    error = argument_error("jobs", ValueError("jobs must be a positive integer (got 0)"))
    assert (error.argument, error.message) == ("jobs", "must be a positive integer (got 0)")


def test_suggestions_and_listings():
    assert suggest("Kp", ["kp", "ki"]) == " (did you mean 'kp'?)"
    assert suggest("zzz", ["kp", "ki"]) == ""
    assert one_of([]) == "none" and one_of(["a"]) == "'a'"
    assert one_of(["c", "a", "b"]) == "'a', 'b' or 'c'"
