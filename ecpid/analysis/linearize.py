"""A plant over one control period, linearised by finite differences at a trimmed state.

The map is the simulation's own: the controls held for the period's substeps (MuJoCo)
or the twin's one Euler step in its update order. Both plant kinds through one
interface, :class:`PeriodMap`; the linearisation is :func:`linearize`.

Design notes and definitions: ``docs/design.md`` (section ``ecpid.analysis.linearize``).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import mujoco
import numpy as np

from ecpid.plants.base import Plant

#: Central-difference step of a state coordinate (rad, m, rad/s, m/s) and, relative to
#: max(1, |u|), of a control: small against every state scale, large against the
#: solver's rounding (the test of this module checks both against analytic maps).
STATE_STEP = 1e-6
CONTROL_STEP = 1e-6
#: A state whose column of A is the unit vector and of C zero, to this absolute
#: tolerance, feeds nothing the loops see (a position on flat ground, a wheel's angle).
INERT_TOL = 1e-7
#: Newton iterations of the trim.
TRIM_ITERATIONS = 4
#: Seconds a MuJoCo plant runs under its trim controls before it is linearised, so
#: contacts and suspension settle (the twins have no such transients), by plant kind.
SETTLE_S = {"mujoco": 1.0, "ideal": 0.0}


class PeriodMap:
    """x -> x after one control period with the loops' controls held (tangent-space
    coordinates), and the loops' measured signals of a state. A MuJoCo plant's state is
    ``MjData``'s (positions, velocities, actuator states) and what its ``step`` keeps
    outside it (``Plant.hidden_state``: the car's tyre loop), whose coordinates are
    ``Plant.hidden_state_names``.

    ``actuators`` and ``signals`` are the loops' (one each, in loop order); ``nsub`` the
    plant steps per control period.
    """

    def __init__(self, plant, actuators: Sequence[str], signals: Sequence[str], nsub: int):
        self.plant = plant
        self.nsub = int(nsub)
        self._act = [plant.actuator_index(a) for a in actuators]
        self._read = [plant.reader(s) for s in signals]
        self.mujoco = isinstance(plant, Plant)
        if self.mujoco:
            m = plant.model
            self.nv, self.na = m.nv, m.na
            # State ``step`` reads outside MjData (the car's tyre loop), after MjData's.
            hidden = tuple(plant.hidden_state_names)
            self.size = 2 * m.nv + m.na + len(hidden)
            self._spec = int(mujoco.mjtState.mjSTATE_INTEGRATION)
            self._saved = np.empty(mujoco.mj_stateSize(m, self._spec))
            # A snapshot: MjData's state, then the plant's hidden state (its coordinates,
            # then memory restored as it was).
            self._mj = self._saved.size
            self._hidden = slice(self._mj, self._mj + len(hidden))
            self.names = [f"dof{i}" for i in range(m.nv)] + [f"vel{i}" for i in range(m.nv)] + \
                         [f"act{i}" for i in range(m.na)] + list(hidden)
        else:
            self.names = list(plant.initial_state_keys)
            self.size = len(self.names)
            self._state_read = [plant.reader(k) for k in self.names]

    # -- the state -------------------------------------------------------------

    def save(self):
        """A snapshot of the plant's whole state (restore with :meth:`restore`)."""
        if self.mujoco:
            mujoco.mj_getState(self.plant.model, self.plant.data, self._saved, self._spec)
            return np.concatenate([self._saved, self.plant.hidden_state()])
        return np.array([r() for r in self._state_read])

    def restore(self, snapshot) -> None:
        if self.mujoco:
            mujoco.mj_setState(self.plant.model, self.plant.data, snapshot[: self._mj], self._spec)
            mujoco.mj_forward(self.plant.model, self.plant.data)
            self.plant.set_hidden_state(snapshot[self._mj:])  # after mj_forward: sensors it recomputes
        else:
            self.plant.reset(**dict(zip(self.names, map(float, snapshot))))

    def perturb(self, snapshot, dx: np.ndarray) -> None:
        """Set the plant to ``snapshot`` moved by ``dx`` (tangent coordinates)."""
        if not self.mujoco:
            self.restore(np.asarray(snapshot) + dx)
            return
        self.restore(snapshot)
        m, d = self.plant.model, self.plant.data
        mujoco.mj_integratePos(m, d.qpos, dx[: self.nv], 1.0)
        d.qvel[:] += dx[self.nv: 2 * self.nv]
        if self.na:
            d.act[:] += dx[2 * self.nv: 2 * self.nv + self.na]
        mujoco.mj_forward(m, d)
        hidden = np.array(snapshot[self._mj:], dtype=float)
        hidden[: self._hidden.stop - self._mj] += dx[2 * self.nv + self.na:]
        self.plant.set_hidden_state(hidden)

    def difference(self, a, b) -> np.ndarray:
        """State ``a`` minus state ``b`` (snapshots), tangent coordinates."""
        if not self.mujoco:
            return np.asarray(a) - np.asarray(b)
        m = self.plant.model
        qa, va, xa = self._split(a)
        qb, vb, xb = self._split(b)
        dq = np.empty(self.nv)
        mujoco.mj_differentiatePos(m, dq, 1.0, qb, qa)
        return np.concatenate([dq, va - vb, xa - xb, np.asarray(a[self._hidden]) - np.asarray(b[self._hidden])])

    def _split(self, snapshot):
        m = self.plant.model
        # mjSTATE_INTEGRATION starts with time, qpos, qvel, act (MuJoCo's documented order).
        q0 = 1
        v0 = q0 + m.nq
        a0 = v0 + m.nv
        return snapshot[q0:v0], snapshot[v0:a0], snapshot[a0:a0 + m.na]

    # -- the map ---------------------------------------------------------------

    def outputs(self) -> np.ndarray:
        """The loops' measured signals now (SI units)."""
        return np.array([r() for r in self._read])

    def step(self, u: np.ndarray) -> None:
        """One control period from the current state with the loops' controls ``u``."""
        ctrl = self.plant.ctrl
        for i, value in zip(self._act, u):
            ctrl[i] = value
        self.plant.step(self.nsub)


@dataclass
class Linearization:
    """``dx+ = A dx + B du``, ``dy = C dx`` about ``(x0, u0)``, over one control period
    ``dt``; states that feed nothing the loops see removed (``removed`` names them)."""

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    dt: float
    u0: np.ndarray  # trim controls, loop order (actuator units)
    y0: np.ndarray  # the loops' measured signals at the operating point
    states: list[str]
    removed: list[str]
    trim_residual: np.ndarray  # y after one period minus y0 at (x0, u0)


def trim(pmap: PeriodMap, snapshot, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Controls that keep the loops' signals where they are over one period (Newton on
    ``y(F(x0, u)) = y(x0)``); returns ``(u, residual)``."""
    pmap.restore(snapshot)
    y0 = pmap.outputs()
    u = np.array(u, dtype=float)

    def after(v):
        pmap.restore(snapshot)
        pmap.step(v)
        return pmap.outputs() - y0

    residual = after(u)
    for _ in range(TRIM_ITERATIONS):
        jac = np.empty((len(u), len(u)))
        for j in range(len(u)):
            h = CONTROL_STEP * max(1.0, abs(u[j]))
            du = np.zeros(len(u))
            du[j] = h
            jac[:, j] = (after(u + du) - after(u - du)) / (2.0 * h)
        try:
            u = u - np.linalg.lstsq(jac, residual, rcond=None)[0]
        except np.linalg.LinAlgError:
            break
        residual = after(u)
    pmap.restore(snapshot)
    return u, residual


def linearize(pmap: PeriodMap, snapshot, u0: np.ndarray, dt: float, *,
              residual: np.ndarray | None = None) -> Linearization:
    """Central differences of the period map at ``(snapshot, u0)``."""
    n, m = pmap.size, len(u0)
    pmap.restore(snapshot)
    y0 = pmap.outputs()
    A, C = np.empty((n, n)), np.empty((len(y0), n))
    pmap.step(u0)
    nominal = pmap.save()

    def image(dx=None, du=None):
        if dx is None:
            pmap.restore(snapshot)
        else:
            pmap.perturb(snapshot, dx)
        y = pmap.outputs()
        pmap.step(u0 if du is None else u0 + du)
        return pmap.difference(pmap.save(), nominal), y

    for j in range(n):
        dx = np.zeros(n)
        dx[j] = STATE_STEP
        plus, y_plus = image(dx=dx)
        minus, y_minus = image(dx=-dx)
        A[:, j] = (plus - minus) / (2.0 * STATE_STEP)
        C[:, j] = (y_plus - y_minus) / (2.0 * STATE_STEP)
    B = np.empty((n, m))
    for j in range(m):
        h = CONTROL_STEP * max(1.0, abs(u0[j]))
        du = np.zeros(m)
        du[j] = h
        B[:, j] = (image(du=du)[0] - image(du=-du)[0]) / (2.0 * h)
    pmap.restore(snapshot)
    keep = [j for j in range(n) if not _inert(A, C, j)]
    return Linearization(A[np.ix_(keep, keep)], B[keep], C[:, keep], dt, np.asarray(u0, dtype=float), y0,
                         [pmap.names[j] for j in keep],
                         [pmap.names[j] for j in range(n) if j not in keep],
                         np.zeros(len(y0)) if residual is None else residual)


def _inert(A: np.ndarray, C: np.ndarray, j: int) -> bool:
    column = A[:, j].copy()
    column[j] -= 1.0
    return bool(np.max(np.abs(column)) <= INERT_TOL and np.max(np.abs(C[:, j])) <= INERT_TOL)


def operating_point(plant, initial: Mapping[str, float], actuators: Sequence[str], signals: Sequence[str],
                    nsub: int, dt: float, *, settle: float = 0.0, observed: Sequence[str] = ()) -> Linearization:
    """Reset ``plant`` to ``initial`` (its initial-state keys), trim the loops' ``signals``,
    let it settle for ``settle`` seconds under the trim controls (MuJoCo contacts), trim
    again, linearise; ``observed`` signals are further outputs (rows of ``C`` and ``y0``
    after the loops'), not trimmed."""
    pmap = PeriodMap(plant, actuators, signals, nsub)
    plant.reset(**initial)
    snapshot = pmap.save()
    u, residual = trim(pmap, snapshot, np.zeros(len(actuators)))
    if settle > 0.0:
        pmap.restore(snapshot)
        for _ in range(int(round(settle / dt))):
            pmap.step(u)
        snapshot = pmap.save()
        u, residual = trim(pmap, snapshot, u)
    if observed:
        pmap = PeriodMap(plant, actuators, [*signals, *observed], nsub)
        residual = np.concatenate([residual, np.zeros(len(observed))])
    return linearize(pmap, snapshot, u, dt, residual=residual)
