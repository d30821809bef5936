"""ecpid.compiled: a kernel compiled by numba gives the numbers of the same function
interpreted, bit for bit (the car's tyre and drag kernels on random inputs over their
range), and a run's numbers do not depend on when its kernels compile."""

import math
import sys

import numpy as np
import pytest

from ecpid import compiled as compiled_module
from ecpid.compiled import KERNELS, compile_from_now, compiling, kernel_named
from ecpid.controllers import ecpidunn, networks
from ecpid.plants.ackermann import aero_drag
from ecpid.plants.tyres import COMMONROAD_TYRE, SENSOR_BLOCK, coefficients, magic_formula, tyre_step


def _inputs(rng, wheels):
    values = rng.normal(size=SENSOR_BLOCK * wheels)
    for w in range(wheels):
        o = SENSOR_BLOCK * w
        values[o + 5] = rng.uniform(-0.1, 0.1)  # camber's sine
        values[o + 6:o + 8] = rng.normal(0.0, 20.0, 2)  # patch velocity, m/s
        values[o + 9] = rng.normal(60.0, 30.0)  # spin, rad/s
        values[o + 10] = abs(rng.normal(5000.0, 2000.0))  # load, N
    return values


@pytest.mark.skipif(not compiling(), reason="numba is not installed: kernels run interpreted")
def test_compiled_tyre_kernel_is_the_interpreted_one_bit_for_bit():
    rng = np.random.default_rng(0)
    c = coefficients(COMMONROAD_TYRE)
    for trial in range(300):
        wheels = 4 if trial % 3 else int(rng.integers(1, 40))
        values = _inputs(rng, wheels)
        settings = np.array([rng.uniform(0.3, 1.2), 0.33, 1.0])
        previous = rng.normal(20.0, 5.0, wheels)
        results = []
        for run in (kernel_named("ecpid.plants.tyres", "tyre_step").compiled(), tyre_step.py_func):
            out, damping, prev = np.zeros(3 * wheels), np.zeros(wheels), previous.copy()
            run(values, c, settings, out, damping, prev)
            results.append((out, damping, prev))
        for compiled, interpreted in zip(*results):
            assert np.array_equal(compiled.view(np.int64), interpreted.view(np.int64))


def test_compile_from_now_ends_the_interpreted_start_where_kernels_compile(monkeypatch):
    """A study's worker (``studies.tune.evaluation._init_worker``) compiles its kernels
    from its first call; with ``ECPID_COMPILE=0`` nothing changes."""
    from ecpid.studies.tune import evaluation

    monkeypatch.setattr(compiled_module, "_interpreted_s", 0.0)
    monkeypatch.setenv("ECPID_COMPILE", "0")
    compile_from_now()
    assert compiled_module._interpreted_s == 0.0
    monkeypatch.delenv("ECPID_COMPILE")
    monkeypatch.setattr(evaluation, "_WORKER", None)
    evaluation._init_worker("a runner")
    assert evaluation._WORKER == "a runner"
    assert compiled_module._interpreted_s == (compiled_module.INTERPRETED_SECONDS if compiling() else 0.0)


@pytest.mark.skipif(not compiling(), reason="numba is not installed: kernels run interpreted")
def test_compiled_drag_kernel_is_the_interpreted_one_bit_for_bit():
    rng = np.random.default_rng(2)
    compiled = kernel_named("ecpid.plants.ackermann", "aero_drag").compiled()
    for _ in range(300):
        velocity, wind, b = rng.normal(0.0, 20.0, 3), rng.normal(0.0, 5.0, 3), rng.uniform(0.0, 1.0)
        forces = []
        for run in (compiled, aero_drag.py_func):
            force = np.zeros(3)
            run(velocity, wind, b, force)
            forces.append(force)
        assert np.array_equal(forces[0].view(np.int64), forces[1].view(np.int64))


def test_the_drag_kernel_is_b_times_the_airspeed_squared_against_it():
    velocity, wind, force = np.array([30.0, 4.0, -1.0]), np.array([-3.0, 2.0, 0.5]), np.zeros(3)
    aero_drag(velocity, wind, 0.33, force)
    airspeed = np.array([33.0, 2.0, -1.5])  # the car's velocity less the wind's, each axis
    # Measured exactly equal to numpy's, magnitude too; bounds 1e-15 (a few ulp).
    np.testing.assert_allclose(force, -0.33 * np.linalg.norm(airspeed) * airspeed, rtol=1e-15)
    assert np.linalg.norm(force) == pytest.approx(0.33 * (33.0**2 + 2.0**2 + 1.5**2), rel=1e-15)


def test_the_kernel_evaluates_the_magic_formula():
    """Each wheel's patch forces are ``magic_formula`` of its slips, rotated into the road
    plane: the kernel and the scalar law are one formula."""
    rng = np.random.default_rng(1)
    c = coefficients(COMMONROAD_TYRE)
    forces = magic_formula(COMMONROAD_TYRE, 0.8)
    values = _inputs(rng, 4)
    out, damping, previous = np.zeros(12), np.zeros(4), np.full(4, 20.0)
    tyre_step(values, c, np.array([0.8, 0.33, 1.0]), out, damping, previous)
    for w in range(4):
        o = SENSOR_BLOCK * w
        hx, hy, yz, vx, vy, spin, load = (values[o + i] for i in (0, 1, 5, 6, 7, 9, 10))
        n = math.hypot(hx, hy)
        ex, ey = hx / n, hy / n
        along, across = vx * ex + vy * ey, vy * ex - vx * ey
        speed = max(abs(along), 1.0)
        fl, ft, _ = forces((spin * 0.33 - along) / speed, math.atan(across / speed), math.asin(yz), load)
        assert out[3 * w] == pytest.approx(fl * ex - ft * ey, rel=1e-12, abs=1e-9)
        assert out[3 * w + 1] == pytest.approx(fl * ey + ft * ex, rel=1e-12, abs=1e-9)
        assert previous[w] == pytest.approx(along, rel=1e-15)


KERNELS_OF_A_BANK = [(ecpidunn, "reference_law"), (ecpidunn, "paper_law"), (networks, "stack_forward")]


@pytest.mark.skipif(not compiling(), reason="numba is not installed: kernels run interpreted")
@pytest.mark.parametrize("mode, network, activation", [("paper", "mlp", "relu"), ("paper", "mlp", "sigmoid"),
                                                       ("paper", "lstm", "relu"), ("reference", "lstm", "relu")])
def test_ecpidunn_kernels_compiled_are_the_interpreted_ones(monkeypatch, mode, network, activation):
    """A bank on the compiled kernels and one on the same functions interpreted give the
    same commands and signals, bit for bit, over runs that saturate and diverge."""
    from ecpid.controllers.ecpidunn import ECPIDUNN, ECPIDUNNBank

    def bank():
        lanes = [ECPIDUNN(2.9, 1.5, 3.5, dt=0.01, mode=mode, network=network, output_activation=activation,
                          seed=s, tau=0.3 + 0.2 * s, output_limits=(-20.0, 20.0) if mode == "paper" else None,
                          gain_limits=(-50.0, 50.0) if s == 2 else None) for s in range(5)]
        return ECPIDUNNBank(lanes)

    rng = np.random.default_rng(3)
    inputs = [(rng.normal(0, 2, 5), rng.normal(0, 2, 5)) for _ in range(400)]
    for module, name in KERNELS_OF_A_BANK:
        kernel_named(module.__name__, name).compiled()
    compiled = bank()
    outputs = [(compiled.update(sp, y).copy(), compiled.signals.copy()) for sp, y in inputs]
    for module, name in KERNELS_OF_A_BANK:
        monkeypatch.setattr(module, name, kernel_named(module.__name__, name).interpreted)
    interpreted = bank()
    for (sp, y), (u, signals) in zip(inputs, outputs):
        assert np.array_equal(interpreted.update(sp, y), u, equal_nan=True)
        assert np.array_equal(interpreted.signals, signals, equal_nan=True)


def _random_network(rng, lstm):
    """A random stack (1 to 3 layers, 1 to 7 inputs and lanes, weights and inputs spread
    over decades, some nan and signed zeros) as ``stack_forward``'s arguments."""
    from ecpid.controllers.networks import DenseStack, ZeroStateLSTMStack

    lanes, n_in = int(rng.integers(1, 8)), int(rng.integers(1, 8))
    sizes = [int(rng.integers(1, 25)) for _ in range(int(rng.integers(0, 3)))] + [3]
    weights = []
    for _ in range(lanes):
        n, layers = n_in, []
        for units in sizes:
            scale = 10.0 ** rng.uniform(-2, 1)
            if lstm:
                layers.append((scale * rng.normal(size=(n, 4 * units)), np.zeros((units, 4 * units)),
                               scale * rng.normal(size=4 * units)))
            else:
                layers.append((scale * rng.normal(size=(n, units)), scale * rng.normal(size=units)))
            n = units
        weights.append(layers)
    # Half the time the last layer's first output (an LSTM's first cell) has -0.0 weights
    # and bias: over inputs >= 0 its pre-activation is exactly -0.0, which ReLU makes +0.0.
    signed_zero = rng.random() < 0.5
    if signed_zero:
        column = 2 * sizes[-1] if lstm else 0
        for layers in weights:
            layers[-1][0][:, column] = -0.0
            layers[-1][-1][column] = -0.0
    x = np.ones((lanes, 1, n_in + 1))
    x[:, 0, :n_in] = rng.normal(0.0, 3.0, (lanes, n_in)) * (rng.random((lanes, n_in)) < 0.9)
    if signed_zero and len(sizes) == 1:  # the inputs are the last layer's
        x[:, 0, :n_in] = np.abs(x[:, 0, :n_in])
    else:
        x[:, 0, :n_in][rng.random((lanes, n_in)) < 0.05] = -0.0
    if rng.random() < 0.2:
        x[0, 0, 0] = math.nan
    if lstm:
        net = ZeroStateLSTMStack(weights, inputs=x)
    else:
        net = DenseStack(weights, activation=str(rng.choice(networks.ACTIVATIONS)), inputs=x)
    return net, (net.inputs, net._weights, net._layers, net._lstm, net._code, net._a, net._z, net._t)


@pytest.mark.parametrize("lstm", [False, True])
def test_the_network_kernels_interpreted_twin_is_its_loops_bit_for_bit(lstm):
    """``stack_forward``'s whole-array twin (what runs before it compiles, and without
    numba) and its loops as Python give the same outputs, bit for bit, and so does the
    compiled kernel where numba is installed: random stacks, lanes, activations, nan,
    exact -0.0 pre-activations."""
    k = kernel_named("ecpid.controllers.networks", "stack_forward")
    forms = [k.py_func, k.interpreted] + ([k.compiled()] if compiling() else [])
    rng = np.random.default_rng(7)
    for _ in range(60):
        net, args = _random_network(rng, lstm)
        outputs = []
        for form in forms:
            out = np.full((net.lanes, 3), 9.0)
            form(*args, out)
            outputs.append(out)
        for out in outputs[1:]:
            assert np.array_equal(out.view(np.int64), outputs[0].view(np.int64))
    assert k.interpreted is not k.py_func


@pytest.fixture
def fresh_kernels(monkeypatch):
    """``fresh(after)``: every kernel as in a new process, run interpreted until ``after``
    seconds have been spent in them (the process's own kernels are put back after the test)."""
    import ecpid.compiled
    import ecpid.controllers.policy  # noqa: F401  (its kernels defined)
    import ecpid.envs.episode  # noqa: F401

    def fresh(after):
        monkeypatch.setattr(ecpid.compiled, "INTERPRETED_SECONDS", after)
        monkeypatch.setattr(ecpid.compiled, "_interpreted_s", 0.0)
        wrapper_of = {id(k._call): k for k in ecpid.compiled.KERNELS if k._call is not None}
        for name, module in list(sys.modules.items()):
            if name.split(".")[0] != "ecpid":
                continue
            for attribute, value in list(vars(module).items()):  # a dispatcher bound by name
                if id(value) in wrapper_of and value is wrapper_of[id(value)]._call:
                    monkeypatch.setattr(module, attribute, wrapper_of[id(value)])
        for k in ecpid.compiled.KERNELS:
            monkeypatch.setattr(k, "_call", None)
    return fresh


#: Compiled from the first call, after 3 ms interpreted (in the middle of every run below:
#: each spends far longer in its kernels interpreted, and the first call is interpreted),
#: and never.
SWITCHES = [0.0, 0.003, math.inf]


@pytest.mark.skipif(not compiling(), reason="numba is not installed: kernels run interpreted")
@pytest.mark.parametrize("name, duration", [("ackermann_step", 0.6), ("pan_tilt_paper", 1.0)])
def test_a_runs_numbers_do_not_depend_on_when_its_kernels_compile(fresh_kernels, name, duration):
    """Every controller of a shipped scenario (EC-PIDUNN's two modes, one diverging, the
    PIDs and the LQR; the car's tyres at every physics step), with noise drawn."""
    from ecpid.experiment.runner import run_scenario
    from ecpid.sim.scenario import load_scenario

    from tests.experiment.test_runner import assert_bit_identical

    base = load_scenario(name)
    loop = next(iter(base.loops))
    noise = [d.model_dump(mode="json") for d in base.disturbances] + [
        {"type": "sensor_noise", "loop": loop, "std": 0.01}, {"type": "actuator_noise", "loop": loop, "std": 0.01}]
    scenario = load_scenario(name, {"duration": duration, "disturbances": noise})
    results = []
    for after in SWITCHES:
        fresh_kernels(after)
        results.append(run_scenario(scenario, seed=5))
        compiled = [k.__name__ for k in KERNELS if k._call is not None and k._call is not k.interpreted]
        assert bool(compiled) == (after < math.inf), (after, compiled)
    assert any(run.diverged for run in results[0].runs.values()) == (name == "pan_tilt_paper")
    for other in results[1:]:
        assert_bit_identical(results[0], other)


@pytest.mark.skipif(not compiling(), reason="numba is not installed: kernels run interpreted")
def test_an_environments_numbers_do_not_depend_on_when_its_kernels_compile(fresh_kernels):
    """The observation and reward kernels, through the Gymnasium environment."""
    from ecpid.envs.gym import make_env

    episodes = []
    for after in SWITCHES:
        fresh_kernels(after)
        env = make_env("pan_tilt_step")
        rng = np.random.default_rng(0)
        observation, _ = env.reset(seed=4)
        steps = [observation]
        for _ in range(60):
            observation, reward, *_ = env.step(rng.uniform(-1.0, 1.0, env.action_space.shape))
            steps += [observation, np.array([reward])]
        env.close()
        episodes.append(np.concatenate(steps))
    for other in episodes[1:]:
        assert np.array_equal(episodes[0].view(np.int64), other.view(np.int64))
