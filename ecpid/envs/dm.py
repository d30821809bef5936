"""Any scenario as a ``dm_env.Environment``: ``make_dm_env`` and :class:`ScenarioDmEnv`.

The same episodes, observation, action and reward as the Gymnasium environment
(``envs.gym``), in dm_env's conventions: ``reset()`` and ``step()`` return
``TimeStep``s; ``step`` on a new environment, or after the last step, starts a new
episode (the action is ignored); a divergence ends the episode with discount 0, the
scenario's duration with discount 1. Episode seeds follow the Gymnasium environment's:
the first episode is scenario seed ``seed``, the next ones are drawn from a generator
seeded with it (entropy where ``seed`` is None), so ``make_dm_env(..., seed=s)`` runs
the episodes of ``reset(seed=s)``, ``reset()``, ``reset()``, ...
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path

import dm_env
import numpy as np
from dm_env import specs

from ecpid.checks import check_seed
from ecpid.envs.episode import SEEDS, make_episode
from ecpid.errors import checked
from ecpid.sim.results import ControllerRun
from ecpid.sim.schema import Scenario


class ScenarioDmEnv(dm_env.Environment):
    """A scenario as a ``dm_env.Environment`` (module docstring); the arguments are
    those of :func:`make_dm_env`. ``seed`` is the scenario seed of the current episode,
    ``run`` its traces, ``layout`` its :class:`~ecpid.envs.layout.Layout`."""

    def __init__(self, scenario: str | Path | Scenario, overrides=None, *, controllers: Mapping[str, str] | None = None,
                 observe: Sequence[str] | None = None, reward: Mapping[str, float] | None = None,
                 seed: int | None = None):
        self._episode = make_episode(scenario, overrides, controllers=controllers, observe=observe, reward=reward)
        self.scenario, self.layout = self._episode.scenario, self._episode.layout
        if seed is not None:
            seed = checked("seed", check_seed, seed)
        self._rng = np.random.default_rng(seed)
        self._next_seed = seed
        layout = self.layout
        self._observation_spec = specs.Array((len(layout.names),), np.float64, name="observation")
        self._action_spec = specs.BoundedArray(layout.low.shape, np.float64, layout.low, layout.high, name="action")

    @property
    def seed(self) -> int | None:
        return self._episode.seed

    @property
    def observation_names(self) -> tuple[str, ...]:
        return self.layout.names

    @property
    def run(self) -> ControllerRun:
        return self._episode.run

    def reset(self) -> dm_env.TimeStep:
        seed = self._next_seed if self._next_seed is not None else int(self._rng.integers(SEEDS))
        self._next_seed = None
        return dm_env.restart(self._episode.start(seed))

    def step(self, action) -> dm_env.TimeStep:
        if self._episode.done:
            return self.reset()
        observation, reward, terminated, truncated = self._episode.step(self.layout.commands(action))
        if terminated:
            return dm_env.termination(reward, observation)
        if truncated:
            return dm_env.truncation(reward, observation)
        return dm_env.transition(reward, observation)

    def observation_spec(self) -> specs.Array:
        return self._observation_spec

    def action_spec(self) -> specs.BoundedArray:
        return self._action_spec


def make_dm_env(scenario: str | Path | Scenario, overrides: Mapping | Sequence[str] | None = None, *,
                controllers: Mapping[str, str] | None = None, observe: Sequence[str] | None = None,
                reward: Mapping[str, float] | None = None, seed: int | None = None) -> ScenarioDmEnv:
    """A scenario as a dm_env environment: the arguments of ``ecpid.make_env``, and
    ``seed``, the first episode's scenario seed (module docstring)."""
    return ScenarioDmEnv(scenario, overrides, controllers=controllers, observe=observe, reward=reward, seed=seed)
