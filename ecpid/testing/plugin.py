"""The pytest plugin: scenario files' ``[expect]`` bounds as test items, and the
``ecpid_run`` fixture.

Registered under the ``pytest11`` entry point (``ecpid``), so installing ecpid installs
it; it does nothing until asked for: ``pytest --ecpid PATH...`` collects every scenario
file with an ``[expect]`` table under the paths pytest collects, and
``ecpid_scenarios = ["scenarios"]`` (``pytest.ini`` or ``[tool.pytest.ini_options]``)
adds those folders to a plain ``pytest`` run and collects the scenario files there.
One item per scenario and controller, ``<file>::<controller>`` (``[seedN]`` with
``--ecpid-seeds N``), each checking that controller's bounds together with the
divergence rule (:mod:`ecpid.sim.expectations`). ``-p no:ecpid`` turns the plugin off.

This module is imported by every pytest start where ecpid is installed, in any project:
it registers options, ini keys and the fixture, and imports ecpid's simulation only
when scenario files are collected or the fixture is used.
"""

from __future__ import annotations

from pathlib import Path

import pytest

PLANTS = ("mujoco", "ideal")


def pytest_addoption(parser: pytest.Parser) -> None:
    group = parser.getgroup("ecpid", "ecpid: scenario [expect] bounds checked under physics")
    group.addoption("--ecpid", action="store_true", default=False,
                    help="collect scenario files (.toml with an [expect] table) under the paths pytest "
                         "collects: one item per scenario and controller")
    group.addoption("--ecpid-seeds", type=int, default=None, metavar="N",
                    help="check every scenario item for seeds 0..N-1, one item each (default: the "
                         "scenario's own seed)")
    group.addoption("--ecpid-plant", choices=PLANTS, default=None,
                    help="run the scenario items on this plant (default: the scenario's own); "
                         "items of a model without an ideal twin are skipped on 'ideal'")
    group.addoption("--ecpid-record", default=None, metavar="DIR",
                    help="keep results.json, traces.parquet and recording.rrd of every failing "
                         "scenario item under DIR (the failure says where)")
    parser.addini("ecpid_scenarios", type="paths", default=[],
                  help="folders or files of scenarios whose [expect] bounds a plain pytest run "
                       "checks (relative to this file)")
    parser.addini("ecpid_markers", type="args", default=[],
                  help="markers every scenario item carries besides 'ecpid' (for instance slow, "
                       "so that -m 'not slow' leaves them out)")


def pytest_configure(config: pytest.Config) -> None:
    config.addinivalue_line("markers", "ecpid: a scenario's [expect] bounds under physics (ecpid plugin)")
    seeds = config.getoption("ecpid_seeds")
    if seeds is not None and seeds < 1:
        raise pytest.UsageError(f"--ecpid-seeds: must be a positive integer (got {seeds})")
    folders = [Path(p) for p in config.getini("ecpid_scenarios")]
    for folder in folders:
        if not folder.exists():
            raise pytest.UsageError(f"ecpid_scenarios: no such file or folder: {folder}")
    # Like testpaths: a run given no paths, from the rootdir, collects the scenario folders
    # too; a run given paths collects what they name (scenario files among them).
    if config.args_source != pytest.Config.ArgsSource.ARGS and config.invocation_params.dir == config.rootpath:
        given = [Path(a).resolve() for a in config.args]
        for folder in folders:
            if not any(folder.resolve().is_relative_to(g) for g in given):
                config.args.append(str(folder))


def _collects(config: pytest.Config, path: Path) -> bool:
    """Whether ``path`` is a file this run reads as a scenario."""
    if path.suffix != ".toml":
        return False
    if config.getoption("ecpid"):
        return True
    return any(path.resolve().is_relative_to(Path(p).resolve()) for p in config.getini("ecpid_scenarios"))


def pytest_collect_file(file_path: Path, parent: pytest.Collector):
    if not _collects(parent.config, file_path):
        return None
    # Only here, where scenario files are collected, is ecpid's simulation imported
    # (MuJoCo, Rerun: about 1 s); this module is loaded by every pytest run.
    from ecpid.testing import scenarios

    return scenarios.ScenarioFile.collect_from(parent, file_path)


@pytest.fixture(scope="session")
def ecpid_run(request: pytest.FixtureRequest):
    """``ecpid_run(scenario, *, controllers=None, seed=None, **overrides)`` runs a scenario
    (a shipped name, or a path: relative ones from the rootdir) and returns its
    :class:`~ecpid.ScenarioResult`, for checks that are not bounds::

        def test_mine_overshoots_less(ecpid_run):
            res = ecpid_run("scenarios/pan.toml", controllers=["mine", "pid"], duration=4.0)
            m = res.metrics
            assert m["mine"]["pan"]["overshoot_pct"] < m["pid"]["pan"]["overshoot_pct"]

    ``overrides`` are key paths of the scenario (``duration=4.0``,
    ``**{"loops.pan.gains.kp": 5.0}``). The same call returns the same result object,
    run once per test process (do not change it). Bad input raises ``ecpid.ConfigError``.
    """
    # Imported when a test asks for the fixture, not when pytest starts (see above).
    from ecpid.testing import scenarios

    return scenarios.RunOnce(request.config.rootpath)
