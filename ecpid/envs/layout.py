"""What an agent gets of a scenario: the loops it drives, its observation, the limits of
its action and the reward's weights (the scenario's ``[env]`` table, or the arguments of
``make_env`` over it). Both environment interfaces build their spaces or specs from it.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np
from pydantic import ValidationError

from ecpid.controllers.policy import observation_names
from ecpid.errors import ConfigError
from ecpid.sim.loop import loop_limits
from ecpid.sim.scenario import check_env_table
from ecpid.sim.schema import Env, EnvReward, Scenario
from ecpid.sim.schema_errors import config_error


@dataclass(frozen=True)
class Layout:
    """An environment's interface to one scenario.

    ``loops``: the loops of the action, in the scenario's loop order; ``held``: the
    others, each with the controller entry that drives it; ``observe``: the signals
    observed after the loops' ``[setpoint, measurement, error]``; ``names``: the name of
    each observation entry; ``low``/``high``: each action's limits (the loop's actuator
    range narrowed by its ``limits``, what a command is saturated to); ``reward``: the
    reward's weights.
    """

    loops: tuple[str, ...]
    held: Mapping[str, str]
    observe: tuple[str, ...]
    names: tuple[str, ...]
    low: np.ndarray
    high: np.ndarray
    reward: EnvReward

    def commands(self, action) -> np.ndarray:
        """``action`` as float64 commands, one per loop of the action; ValueError naming
        the shape expected, or the loop whose command is not finite."""
        try:
            if getattr(action, "dtype", None) is not None and action.dtype.kind == "c":
                raise TypeError  # numpy would drop the imaginary parts, with a warning only
            commands = np.asarray(action, dtype=np.float64)
        except (TypeError, ValueError):
            raise ValueError(f"action must be {len(self.loops)} numbers (one command per loop: "
                             f"{', '.join(self.loops)}), got {action!r}") from None
        if commands.shape != self.low.shape:
            raise ValueError(f"action has shape {commands.shape}, expected {self.low.shape}: one command per "
                             f"loop ({', '.join(self.loops)})")
        # One product for the common case (finite unless a command is not, or it overflows).
        if not math.isfinite(commands @ commands) and not np.isfinite(commands).all():
            i = int(np.flatnonzero(~np.isfinite(commands))[0])
            raise ValueError(f"action for loop '{self.loops[i]}' is not finite ({commands[i]})")
        return commands


def env_layout(scenario: Scenario, plant, *, controllers: Mapping[str, str] | None = None,
               observe: Sequence[str] | None = None, reward: Mapping[str, float] | None = None) -> Layout:
    """The layout of ``scenario`` on ``plant``: its ``[env]`` table, with ``controllers``
    (loop -> controller entry), ``observe`` (signal names) and ``reward`` (weights
    ``error``, ``effort``) replacing its values where given. ConfigError (one line,
    naming the argument) for a name the scenario or the plant does not have."""
    data = scenario.env.model_dump()
    for name, value in (("controllers", controllers), ("observe", observe)):
        if value is not None:
            data[name] = dict(value) if name == "controllers" and isinstance(value, Mapping) else value
    if reward is not None:
        if not isinstance(reward, Mapping):
            raise ConfigError(f"must be a mapping of weights (error, effort), got {reward!r}", argument="reward")
        data["reward"] = {**data["reward"], **reward}
    if isinstance(data["observe"], str):
        raise ConfigError(f"must be a list of signal names, got the string {data['observe']!r}", argument="observe")
    try:
        env = Env.model_validate(data)
    except ValidationError as error:
        found = config_error(error, "", Env)
        raise ConfigError(found.message, argument=found.key) from None

    def fail(key: str, message: str):
        raise ConfigError(message, argument=key)

    check_env_table(scenario, env, plant, fail)
    loops = tuple(name for name in scenario.loops if name not in env.controllers)
    limits = np.array([loop_limits(plant, scenario.loops[name]) for name in loops], dtype=float).reshape(-1, 2)
    return Layout(loops=loops, held=dict(env.controllers), observe=tuple(env.observe),
                  names=observation_names(loops, env.observe), low=limits[:, 0].copy(), high=limits[:, 1].copy(),
                  reward=env.reward)
