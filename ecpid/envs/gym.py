"""Any scenario as a Gymnasium environment: ``make_env`` and :class:`ScenarioEnv`.

One ``step`` is one control step of the scenario (``envs.episode``). The action is one
command per loop of the agent's (the loops no ``[env] controllers`` entry holds), in the
actuators' units, a ``Box`` of the loops' limits; a command outside them is saturated as
the runner saturates a controller's. The observation (float64) is, per loop of the
action, ``[setpoint, measurement, error]`` as a controller sees them, then the
``observe``d signals (``ScenarioEnv.observation_names``). ``reset(seed=s)`` starts the
run of scenario seed ``s`` (``ecpid run --seed s``); ``reset()`` draws the next seed
from the environment's generator (``info["seed"]`` says which ran). ``terminated``: the
run diverged (``info["reason"]``); ``truncated``: it reached the scenario's duration.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path

import gymnasium
import numpy as np
from gymnasium import spaces

from ecpid.envs.episode import SEEDS, make_episode
from ecpid.envs.render import View
from ecpid.errors import ConfigError, one_of
from ecpid.sim.results import ControllerRun
from ecpid.sim.schema import Scenario

class ScenarioEnv(gymnasium.Env):
    """A scenario as a ``gymnasium.Env`` (module docstring); the arguments are those of
    :func:`make_env`. ``run`` is the current episode's
    :class:`~ecpid.sim.results.ControllerRun` (the traces ``ecpid run`` would give),
    ``layout`` its :class:`~ecpid.envs.layout.Layout`."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": 10}

    def __init__(self, scenario: str | Path | Scenario, overrides=None, *, controllers: Mapping[str, str] | None = None,
                 observe: Sequence[str] | None = None, reward: Mapping[str, float] | None = None,
                 render_mode: str | None = None):
        if render_mode not in (None, *self.metadata["render_modes"]):
            raise ConfigError(f"unknown render mode {render_mode!r}; allowed: "
                              f"{one_of(self.metadata['render_modes'])} or None", argument="render_mode")
        self._episode = make_episode(scenario, overrides, controllers=controllers, observe=observe, reward=reward)
        self.scenario = self._episode.scenario
        self.layout = layout = self._episode.layout
        self.render_mode = render_mode
        self.metadata = {**self.metadata, "render_fps": 1.0 / self.scenario.physics.control_period}
        self.action_space = spaces.Box(layout.low, layout.high, dtype=np.float64)
        self.observation_space = spaces.Box(-np.inf, np.inf, shape=(len(layout.names),), dtype=np.float64)
        self._view: View | None = None
        self._view_plant = None

    @property
    def observation_names(self) -> tuple[str, ...]:
        """The name of each observation entry: ``<loop>.setpoint``, ``.measurement``,
        ``.error`` per loop of the action, then the observed signals."""
        return self.layout.names

    @property
    def run(self) -> ControllerRun:
        """The traces of the current episode (every loop; NaN after its end)."""
        return self._episode.run

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        if options:
            raise ValueError(f"reset takes no options, got {sorted(options)}")
        scenario_seed = seed if seed is not None else int(self.np_random.integers(SEEDS))
        observation = self._episode.start(scenario_seed)
        return observation, {"seed": scenario_seed, "time": 0.0}

    def step(self, action):
        episode = self._episode
        if episode.done:
            raise RuntimeError("the episode has ended (or not begun): call reset()")
        observation, reward, terminated, truncated = episode.step(self.layout.commands(action))
        info = {"seed": episode.seed, "time": episode.time}
        if terminated:
            info["reason"] = episode.reason
        return observation, reward, terminated, truncated, info

    def render(self):
        """The plant's state now as an RGB image (``render_mode="rgb_array"``): the
        head's camera on the pan-tilt, the chase camera on the car (``envs.render``)."""
        if self.render_mode is None:
            gymnasium.logger.warn("render() without a render_mode: make the environment with "
                                  "render_mode='rgb_array'")
            return None
        plant = self._episode.plant
        if self._view is None or self._view_plant is not plant:  # a randomised model is a new plant
            self.close()
            self._view, self._view_plant = View(plant), plant
        return self._view.render(plant)

    def close(self) -> None:
        if self._view is not None:
            self._view.close()
            self._view, self._view_plant = None, None


def make_env(scenario: str | Path | Scenario, overrides: Mapping | Sequence[str] | None = None, *,
             controllers: Mapping[str, str] | None = None, observe: Sequence[str] | None = None,
             reward: Mapping[str, float] | None = None, render_mode: str | None = None) -> ScenarioEnv:
    """A scenario as a Gymnasium environment (module docstring).

    ``scenario``: a shipped name, a path, or a loaded Scenario; ``overrides`` as for
    ``load_scenario``. ``controllers`` (loop -> controller entry), ``observe`` (plant
    signals) and ``reward`` (weights ``error``, ``effort``) replace the scenario's
    ``[env]`` values. ConfigError, one line, for bad input; ValueError from ``step``
    for an action of the wrong shape or a non-finite command.
    """
    return ScenarioEnv(scenario, overrides, controllers=controllers, observe=observe, reward=reward,
                       render_mode=render_mode)
