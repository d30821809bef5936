"""The settings of ``ecpid reproduce``: defaults, bad arguments, the command line."""

from __future__ import annotations

from pathlib import Path

import pytest

from ecpid.errors import ConfigError
from ecpid.studies.reproduce.settings import DEFAULT_CLAIMS, make_settings


def test_settings_and_their_command_line():
    full = make_settings()
    assert full.command() == "ecpid reproduce" and full.claims == DEFAULT_CLAIMS and full.seeds is None
    assert (make_settings(out="x", quick=True, seeds=5).command() == "ecpid reproduce --out x --quick --seeds 5")
    assert make_settings(claims="c.toml").command() == "ecpid reproduce --claims c.toml"
    assert make_settings(out=Path("runs/reproduce")).out == Path("runs/reproduce")


@pytest.mark.parametrize("kwargs, argument", [
    ({"seeds": 0}, "seeds"), ({"seeds": True}, "seeds"), ({"seeds": 2.0}, "seeds"),
    ({"jobs": 0}, "jobs"), ({"backend": "slurm"}, "backend"),
])
def test_bad_arguments_name_the_argument(kwargs, argument):
    with pytest.raises(ConfigError) as caught:
        make_settings(**kwargs)
    assert caught.value.argument == argument and caught.value.key is None
    assert str(caught.value).startswith(f"{argument}: ")
