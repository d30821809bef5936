"""The pytest checks of overshoot and settling under full physics.

Each shipped scenario's ``[expect]`` bounds are checked through the same code as
``ecpid check`` (``job.execute`` + ``results.check_expectations``). The bounds
live in the scenario files, each with the measured value and the margin.
"""

import pytest

from ecpid.job import execute
from ecpid.results import check_expectations, format_failures
from ecpid.scenario import load_scenario, shipped_scenarios


@pytest.mark.parametrize("name", sorted(shipped_scenarios()))
def test_shipped_scenario_meets_its_expectations(name):
    scenario = load_scenario(name)
    assert scenario.expect, f"{name} states no expectations"
    failures = check_expectations(execute(scenario, None))
    assert not failures, "\n" + format_failures(failures)
