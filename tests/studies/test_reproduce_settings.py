"""The settings of ``ecpid reproduce``: defaults, the quick set, bad arguments, the command line."""

from __future__ import annotations

from pathlib import Path

import pytest

from ecpid.errors import ConfigError
from ecpid.studies.reproduce.settings import DEFAULT_SEEDS, QUICK_SEEDS, make_settings


def test_quick_and_full_settings():
    quick, full = make_settings(quick=True), make_settings()
    assert (quick.seeds, full.seeds) == (QUICK_SEEDS, DEFAULT_SEEDS)
    assert len(quick.tau_values) == len(quick.rho0_scales) == len(quick.levels) == 2
    assert 0.0 in quick.levels and 0.0 in full.levels  # level 0: the undisturbed scenario
    assert full.command() == "ecpid reproduce"
    assert (make_settings(out="x", quick=True, seeds=5).command()
            == "ecpid reproduce --out x --quick --seeds 5")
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
