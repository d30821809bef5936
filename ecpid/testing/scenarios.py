"""Scenario files as pytest items: one per scenario and controller (and seed), checking
that controller's ``[expect]`` bounds and the divergence rule together, through
:func:`~ecpid.sim.expectations.check_expectations`, the check of ``ecpid check``.

A scenario runs once per test process (an xdist worker is one) for each seed and
plant: its first item runs every controller whose item was selected, the others read
that result. Under ``--ecpid-seeds``, a controller with no random parts
(``experiment.runner.random_parts``) is the same run at every seed: it runs once, at
the first of its seeds to be checked, and each of its seed items checks that run. The
plugin's entry module (``ecpid.testing.plugin``) imports this one only when scenario
files are collected.
"""

from __future__ import annotations

import dataclasses
import functools
import re
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import pytest

from ecpid.errors import ConfigError
from ecpid.experiment.runner import random_parts, run_scenario
from ecpid.sim.expectations import check_expectations, describe_failure, expectation_bounds
from ecpid.sim.loading import read_scenario
from ecpid.sim.results import ScenarioResult
from ecpid.sim.scenario import load_scenario
from ecpid.sim.schema import Scenario

#: The item of a scenario file that does not load: its one-line error.
LOAD_ITEM = "load"

_RESULTS = pytest.StashKey[dict]()


class ScenarioFile(pytest.File):
    """A scenario file with an ``[expect]`` table: its items, one per controller and seed."""

    @classmethod
    def collect_from(cls, parent: pytest.Collector, path: Path) -> "ScenarioFile | None":
        """The collector of ``path`` if it is a scenario that states expectations (or
        fails to read: bad input is reported, not passed over); None for other TOML
        files and for shared bases (``_*.toml``, which scenarios extend)."""
        if path.name.startswith("_"):
            return None
        try:
            if "expect" not in read_scenario(str(path)).data:
                return None
        except ConfigError:
            pass  # reported by the file's one item
        return cls.from_parent(parent, path=path)

    def collect(self):
        config = self.config
        plant = config.getoption("ecpid_plant")
        try:
            scenario = load_scenario(str(self.path))
        except ConfigError as error:
            yield ConfigErrorItem.from_parent(self, name=LOAD_ITEM, error=error)
            return
        skip = None
        if plant is not None and plant != scenario.plant:
            try:
                scenario = load_scenario(str(self.path), {"plant": plant})
            except ConfigError as error:
                if error.key != "plant":
                    yield ConfigErrorItem.from_parent(self, name=LOAD_ITEM, error=error)
                    return
                skip = f"plant {plant}: {error.message}"  # no ideal twin of a user's model
        count = config.getoption("ecpid_seeds")
        seeds: Sequence[int | None] = [None] if count is None else range(count)
        markers = ["ecpid", *config.getini("ecpid_markers")]
        group = pytest.mark.xdist_group(str(self.path)) if config.pluginmanager.hasplugin("xdist") else None
        for controller in scenario.controllers:
            for seed in seeds:
                name = controller if seed is None else f"{controller}[seed{seed}]"
                item = ScenarioItem.from_parent(self, name=name, scenario=scenario, controller=controller,
                                                seed=seed)
                for marker in markers:
                    item.add_marker(marker)
                if group is not None:  # `--dist loadgroup` keeps a file's items on one worker
                    item.add_marker(group)
                if skip is not None:
                    item.add_marker(pytest.mark.skip(reason=skip))
                yield item


class ConfigErrorItem(pytest.Item):
    """A scenario file that does not load (bad TOML, schema, impossible bound): one
    failing item whose report is the one-line error."""

    def __init__(self, *, error: ConfigError, **kwargs):
        super().__init__(**kwargs)
        self.error = error
        for marker in ["ecpid", *self.config.getini("ecpid_markers")]:
            self.add_marker(marker)

    def runtest(self) -> None:
        raise self.error

    def repr_failure(self, excinfo, style=None):
        return str(excinfo.value)

    def reportinfo(self):
        return self.path, 0, f"[ecpid] {self.path.name}::{LOAD_ITEM}"


class ExpectationsUnmet(AssertionError):
    """A controller's unmet expectations; its text is the report."""


class ScenarioItem(pytest.Item):
    """One controller's ``[expect]`` bounds and divergence check on one scenario and seed."""

    def __init__(self, *, scenario: Scenario, controller: str, seed: int | None, **kwargs):
        super().__init__(**kwargs)
        self.scenario = scenario
        self.controller = controller
        self.seed = seed

    def runtest(self) -> None:
        result = self._result()
        failures = [f for f in check_expectations(result) if f.controller == self.controller]
        if not failures:
            return
        bounds = sum(len(b) for b in expectation_bounds(self.scenario, self.controller).values())
        # A divergence other than expected leaves the bounds unchecked (sim.expectations).
        unchecked = bounds if failures[0].metric == "diverged" else 0
        checked = bounds - unchecked
        checks = "the divergence rule" + (f" and {checked} metric bound{'s' * (checked != 1)}" if checked else "")
        seed = result.seed if self.seed is None else self.seed
        lines = [f"{self.controller} on {self.scenario.name} (seed {seed}, plant {self.scenario.plant}): "
                 f"{len(failures)} of {checked + 1} check{'s' * bool(checked)} failed ({checks})"]
        if seed != result.seed:
            lines[0] += f"; no random parts: the same run at every seed, made at seed {result.seed}"
        if unchecked:
            why = ("a diverged run has no metrics" if result.runs[self.controller].diverged
                   else "it was expected to diverge")
            counted = "its metric bound was" if unchecked == 1 else f"its {unchecked} metric bounds were"
            lines[0] += f"; {why}, so {counted} not checked"
        lines += [f"  {describe_failure(result, f)}" for f in failures]
        record = self.config.getoption("ecpid_record")
        if record is not None:
            lines.append(self._record(Path(record)))
        raise ExpectationsUnmet("\n".join(lines))

    @functools.cached_property
    def alike(self) -> bool:
        """Whether this seed item's run is the same at every seed (no random parts)."""
        return self.seed is not None and not random_parts(self.scenario, self.controller)

    def _result(self) -> ScenarioResult:
        """The scenario's result for this item's seed: run once per process, with every
        controller of this file and seed selected in this session; the file's controllers
        alike at every seed run once, together, at the first seed checked."""
        cache = self.config.stash.setdefault(_RESULTS, {})
        key = (str(self.path), "every seed" if self.alike else self.seed, self.scenario.plant)
        if key not in cache:
            names = list(dict.fromkeys(
                i.controller for i in self.session.items
                if isinstance(i, ScenarioItem) and i.parent is self.parent and i.alike == self.alike
                and (self.alike or i.seed == self.seed)))
            try:
                result = run_scenario(self.scenario, names or [self.controller], seed=self.seed)
            except ConfigError as error:  # refused (memory): every item of it says so
                cache[key] = error
            else:
                if result.interrupted:  # run_scenario keeps what ran; pytest must stop
                    raise KeyboardInterrupt
                cache[key] = _without_traces(result)
        outcome = cache[key]
        if isinstance(outcome, ConfigError):
            raise outcome
        if self.controller not in outcome.runs:  # selected after the run (pytest --lf ...)
            extra = run_scenario(self.scenario, [self.controller], seed=self.seed)
            outcome.runs.update(_without_traces(extra).runs)
        return outcome

    def _record(self, folder: Path) -> str:
        """Run this item again with its recording into ``folder`` (the same numbers: same
        scenario and seed); the line that says where."""
        seed = "" if self.seed is None else f"-seed{self.seed}"
        out = folder / _plain(f"{self.path.stem}-{self.controller}{seed}")
        try:
            again = run_scenario(self.scenario, [self.controller], seed=self.seed, out=out, overwrite=True,
                                 recording=True)
        except ConfigError as error:
            return f"  not recorded: {error}"
        return (f"  recorded: {again.folder} (results.json, traces.parquet, recording.rrd; "
                f"ecpid view {again.folder})")

    def repr_failure(self, excinfo, style=None):
        if isinstance(excinfo.value, (ExpectationsUnmet, ConfigError)):
            return str(excinfo.value)
        return super().repr_failure(excinfo, style=style)

    def reportinfo(self):
        # Not the node id's own tail, which pytest would rewrite as a dotted Python name.
        return self.path, 0, f"[ecpid] {self.path.name}::{self.name}"


def _without_traces(result: ScenarioResult) -> ScenarioResult:
    """``result`` with its metrics and how each run ended, without the traces (what the
    checks read; kept for every scenario of the session)."""
    runs = {name: dataclasses.replace(run, time=np.zeros(0), loops={}, frames=None)
            for name, run in result.runs.items()}
    return dataclasses.replace(result, runs=runs)


def _plain(name: str) -> str:
    """``name`` as a plain folder name (no separators or brackets)."""
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", name)


class RunOnce:
    """The ``ecpid_run`` fixture's function: one run per distinct call, kept for the
    session. Relative scenario paths are taken from ``root`` (pytest's rootdir)."""

    def __init__(self, root: Path):
        self.root = Path(root)
        self._results: dict[str, ScenarioResult] = {}

    def __call__(self, scenario: str | Path, *, controllers: Sequence[str] | None = None,
                 seed: int | None = None, **overrides) -> ScenarioResult:
        path = Path(scenario)
        if path.suffix == ".toml" and not path.is_absolute():
            path = self.root / path
        where = str(path) if path.suffix == ".toml" else str(scenario)
        key = repr((where, None if controllers is None else tuple(controllers), seed, sorted(overrides.items())))
        if key not in self._results:
            loaded = load_scenario(where, overrides or None)
            self._results[key] = run_scenario(loaded, controllers, seed=seed)
        return self._results[key]
