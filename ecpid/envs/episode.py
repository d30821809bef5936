"""One run of a scenario driven by an agent, one control step at a time.

An :class:`Episode` is the runner's closed loop (``sim.loop.ClosedLoop``) of one run
whose agent's loops have no controller: each :meth:`~Episode.step` hands the agent's
commands to ``decide`` and runs ``act`` and ``advance``, so delays, noise, actuator
offsets, saturation, disturbances and divergence are exactly those of ``ecpid run``.
:meth:`~Episode.start` builds the run of one scenario seed as ``ecpid run --seed``
does (its model randomisation, plan and the held loops' controllers).

The reward of a step is that of the state it leads to: minus ``error`` times the sum,
over the agent's loops, of the squared error (setpoint minus measurement, without
sensor noise or delay) over the loop's setpoint range in this run (1 where the setpoint
is constant), minus ``effort`` times the sum of the squared applied command over the
loop's command limit. The observation after the last step (the scenario's duration),
or after a divergence, is the plant's state then: its measurements as they are (the
control grid, and with it the sensor noise and delay, ends there), the last setpoints.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ecpid.angles import wrap_angle
from ecpid.compiled import kernel
from ecpid.controllers.policy import observation
from ecpid.envs.layout import Layout, env_layout
from ecpid.errors import ConfigError
from ecpid.experiment.runner import build_controllers, resolved_model_params, with_seed
from ecpid.plants import registry as _plants
from ecpid.sim.loop import ClosedLoop, RunSetup
from ecpid.sim.plan import Plan
from ecpid.sim.results import ControllerRun
from ecpid.sim.scenario import load_scenario
from ecpid.sim.schema import Scenario

#: The run's name in its traces (``Episode.run``).
RUN_NAME = "agent"
#: The scenario seeds an environment's unseeded reset draws from: [0, SEEDS).
SEEDS = 2**31


class Episode:
    """Runs of ``scenario`` (validated) with ``layout``'s loops decided by an agent.

    ``plant`` is the plant of the run (built per seed where the scenario randomises the
    model, else kept), ``run`` its :class:`~ecpid.sim.results.ControllerRun` with the
    traces of every loop (the agent's commands as ``command``), ``done`` whether it has
    ended, ``reason`` why it diverged (None if it has not).
    """

    def __init__(self, scenario: Scenario, layout: Layout, plant=None):
        self.scenario, self.layout = scenario, layout
        self.plant, self._plant_key = plant, None
        if plant is not None:
            self._plant_key = _params_key(resolved_model_params(scenario))
        names = list(scenario.loops)
        self._acting = np.array([names.index(loop) for loop in layout.loops], dtype=np.int64)
        self._angle = [i for i, loop in enumerate(layout.loops) if scenario.loops[loop].angle]
        m, s = len(layout.loops), len(layout.observe)
        # The agent's loops are every loop in order (the common case): the loop's own
        # step buffers are read in place; otherwise gathered into these.
        self._in_place = layout.loops == tuple(names)
        self._gathered = [np.zeros(m) for _ in range(4)]  # setpoints, seen, error, applied
        self._observed = np.zeros(s)
        self._observation = np.zeros(3 * m + s)
        self.loop: ClosedLoop | None = None
        self.seed: int | None = None

    # -- an episode ----------------------------------------------------------------

    def start(self, seed: int) -> np.ndarray:
        """Begin the run of scenario seed ``seed``; return its first observation (new)."""
        s = with_seed(self.scenario, seed)
        params = resolved_model_params(s)
        key = _params_key(params)
        if self.plant is None or key != self._plant_key:
            self.plant = _plants.make_plant(s.model_ref, params, timestep=s.timestep, backend=s.plant,
                                            integrator=s.physics.integrator)
            self._plant_key = key
        plant = self.plant
        plan = Plan(s, plant)
        names = list(s.loops)
        drivers: list = [None] * len(names)
        built: dict[str, list] = {}
        for loop, entry in self.layout.held.items():
            if entry not in built:
                built[entry] = build_controllers(s, entry)
            drivers[names.index(loop)] = built[entry][names.index(loop)]
        self.loop = loop = ClosedLoop([RunSetup(RUN_NAME, s, plant, plan, drivers)])
        self.seed = seed
        acting = self._acting
        self._readers = [plant.reader(signal) for signal in self.layout.observe]
        self._measures = [plant.reader(s.loops[name].measure) for name in self.layout.loops]
        self._last_setpoint = plan.setpoint[acting, -1].copy()
        spread = np.ptp(plan.setpoint[acting], axis=1)
        self._inv_range = 1.0 / np.where(spread > 0.0, spread, 1.0)
        limit = np.maximum(np.abs(loop.low[acting, 0]), np.abs(loop.high[acting, 0]))
        self._inv_limit = 1.0 / np.where(limit > 0.0, limit, 1.0)
        self._w_error, self._w_effort = self.layout.reward.error, self.layout.reward.effort
        # The loop's step buffers, (loops, 1): their column views, and what is read of them.
        self._now = [loop.setpoint[:, 0], loop.seen[:, 0], loop.error[:, 0], loop.applied[:, 0]]
        self._setpoints, self._seen, self._error, self._applied = self._now if self._in_place else self._gathered
        loop.observe()
        return self._observe().copy()

    def step(self, commands: np.ndarray) -> tuple[np.ndarray, float, bool, bool]:
        """One control step with the agent's ``commands`` (checked by the caller: finite,
        one per loop of the layout): ``(observation, reward, terminated, truncated)``,
        the observation new. Terminated: the run diverged (``reason``); truncated: it
        reached the scenario's duration."""
        loop = self.loop
        loop.decide(commands)
        loop.act()
        loop.advance()
        if not self._in_place:
            self._now[3].take(self._acting, out=self._applied)
        if loop.done:
            obs, error = self._final()
            loop.finish()
        else:
            loop.observe()
            obs, error = self._observe(), self._error
        reward = _reward(error, self._inv_range, self._applied, self._inv_limit, self._w_error, self._w_effort)
        diverged = loop.runs[0].diverged
        return obs.copy(), reward, diverged, not diverged and loop.k >= loop.n

    @property
    def run(self) -> ControllerRun:
        if self.loop is None:
            raise RuntimeError("no episode yet: call reset()")
        return self.loop.runs[0]

    @property
    def done(self) -> bool:
        return self.loop is None or self.loop.done

    @property
    def reason(self) -> str | None:
        return None if self.loop is None else self.run.reason

    @property
    def time(self) -> float:
        """Seconds since the start of the run (the control grid's time of the next step)."""
        return 0.0 if self.loop is None else self.loop.k * self.loop.dt

    # -- observations --------------------------------------------------------------

    def _observe(self) -> np.ndarray:
        """The observation of the step the loop has just observed (what its controllers
        see); the true errors of the agent's loops into ``_error``."""
        if not self._in_place:
            for now, gathered in zip(self._now[:3], self._gathered[:3]):
                now.take(self._acting, out=gathered)
        if self._readers:
            self._observed[:] = [read() for read in self._readers]
        return observation(self._setpoints, self._seen, self._observed, self._observation)

    def _final(self) -> tuple[np.ndarray, np.ndarray]:
        """The observation of the plant's state at the end of the run (module docstring),
        and the error the reward is taken of."""
        y = np.array([read() for read in self._measures])
        e = self._last_setpoint - y
        for i in self._angle:
            e[i] = wrap_angle(e[i])
        if self._readers:
            self._observed[:] = [read() for read in self._readers]
        return observation(y + e, y, self._observed, self._observation), e


def make_episode(scenario: str | Path | Scenario, overrides=None, *, controllers=None, observe=None,
                 reward=None) -> Episode:
    """The :class:`Episode` of a scenario (a shipped name, a path, or a loaded
    :class:`~ecpid.sim.schema.Scenario`, which takes no ``overrides``) with the layout
    of :func:`~ecpid.envs.layout.env_layout`; ConfigError with one line for bad input."""
    if isinstance(scenario, Scenario):
        if overrides:
            raise ConfigError("apply when a scenario is loaded: give its name or path, or load it with them",
                              argument="overrides")
    else:
        scenario = load_scenario(scenario, overrides)
    plant = _plants.make_plant(scenario.model_ref, resolved_model_params(scenario), timestep=scenario.timestep,
                               backend=scenario.plant, integrator=scenario.physics.integrator)
    layout = env_layout(scenario, plant, controllers=controllers, observe=observe, reward=reward)
    return Episode(scenario, layout, plant)


@kernel
def _reward(error, inv_range, applied, inv_limit, w_error, w_effort) -> float:
    """The step's reward (module docstring); each sum of squares in loop order."""
    errors = 0.0
    for i in range(len(error)):
        x = error[i] * inv_range[i]
        errors += x * x
    effort = 0.0
    for i in range(len(applied)):
        x = applied[i] * inv_limit[i]
        effort += x * x
    return -(w_error * errors + w_effort * effort)


def _params_key(params: dict) -> tuple:
    return tuple(sorted(params.items()))
