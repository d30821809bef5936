"""Train a small network policy on pan_tilt_step with augmented random search, and save it.

    python examples/trained_policy/train.py            # writes policy.npz beside this file

Augmented random search (ARS V1-t: Mania, Guy and Recht, "Simple random search of static
linear policies is competitive for reinforcement learning", NeurIPS 2018) in numpy: each
iteration perturbs the parameters along ``--directions`` random directions, both ways,
runs one episode of ``ecpid.make_env("pan_tilt_step", ...)`` per perturbation, and steps
along the ``--top`` best directions, their return differences scaled by the returns'
spread. The network: the environment's 8 observations (per axis setpoint, measurement and
error, then both rates), scaled by fixed typical magnitudes (``SCALES``; ARS V2's running
statistics, dominated by the wild states of the first policies, hid the rates and never
learnt damping), one hidden layer of ``--hidden`` tanh units, two tanh outputs scaled to
the torque limits (+-20 N m). Training episodes are ``--duration`` seconds of
pan_tilt_step with its steps at other times and heights (``--variants``; the first is the
scenario's own: steps at 0.5 s), so that the policy follows the setpoint, not the clock of
one episode. The reward is the environment's (``[env]`` table: squared error over the
step height, a small effort term). Seeded: the same arguments give the same policy, bit
for bit, on the same machine and numpy.

Then ``ecpid run`` compares it (``README.md`` beside this file).
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

import ecpid
from ecpid.controllers.policy import MLP

HERE = Path(__file__).resolve().parent


class Network:
    """The policy's parameters as one flat vector, and the MLP they make."""

    def __init__(self, inputs: int, hidden: int, outputs: int, rng: np.random.Generator):
        self.shapes = [(hidden, inputs), (hidden,), (outputs, hidden), (outputs,)]
        self.sizes = [int(np.prod(s)) for s in self.shapes]
        # A random hidden layer (so the outputs respond to the inputs from the start), zero outputs.
        first = rng.normal(0.0, 1.0 / np.sqrt(inputs), self.shapes[0])
        self.theta = np.concatenate([first.ravel(), np.zeros(sum(self.sizes[1:]))])

    def mlp(self, theta, env, mean, std) -> MLP:
        w0, b0, w1, b1 = (part.reshape(shape) for part, shape in
                          zip(np.split(theta, np.cumsum(self.sizes)[:-1]), self.shapes))
        return MLP([w0, w1], [b0, b1], loops=env.layout.loops, observe=env.layout.observe, activation="tanh",
                   output_activation="tanh", obs_mean=mean, obs_std=std, action_scale=env.action_space.high)


#: The observations' scales (the network's input is the observation over them): angles and
#: errors in units of 0.5 rad, rates in units of 2 rad/s.
SCALES = {"setpoint": 0.5, "measurement": 0.5, "error": 0.5, "rate": 2.0}


def scales(names) -> np.ndarray:
    """The scale of each observation entry, by its name."""
    return np.array([SCALES["rate"] if name.endswith("_rate") else SCALES[name.rsplit(".", 1)[1]]
                     for name in names])


def episode(env, policy: MLP, seed: int) -> float:
    """The return of one episode of ``policy``."""
    obs, _ = env.reset(seed=seed)
    total = 0.0
    while True:
        obs, reward, terminated, truncated, _ = env.step(policy(obs))
        total += reward
        if terminated or truncated:
            return total


def variants(count: int, duration: float, rng: np.random.Generator) -> list:
    """``count`` environments of pan_tilt_step whose steps come at other times and
    heights (the first one: the scenario's own), so that the policy learns to follow the
    setpoint rather than the clock of one episode."""
    envs = [ecpid.make_env("pan_tilt_step", {"duration": duration})]
    for _ in range(count - 1):
        at = float(rng.uniform(0.2, 1.0))
        # Heights of either sign, none tiny: the reward's error is relative to the step's height.
        steps = {f"loops.{loop}.setpoint": {"type": "steps", "initial": 0.0, "times": [at],
                                            "values": [float(rng.choice([-1.0, 1.0]) * rng.uniform(low, high))]}
                 for loop, low, high in (("pan", 0.2, 0.6), ("tilt", 0.15, 0.4))}
        envs.append(ecpid.make_env("pan_tilt_step", {"duration": duration, **steps}))
    return envs


def train(*, iterations: int, directions: int, top: int, step_size: float, noise: float, hidden: int,
          duration: float, variants_count: int, seed: int, report=print) -> tuple[MLP, list[float]]:
    """The trained policy and the mean return of the unperturbed policy over the variants
    after each iteration."""
    rng = np.random.default_rng(seed)
    envs = variants(variants_count, duration, rng)
    env = envs[0]
    size = len(env.observation_names)
    net = Network(size, hidden, env.action_space.shape[0], rng)
    mean, std = np.zeros(size), scales(env.observation_names)
    history = []
    for it in range(iterations):
        deltas = rng.standard_normal((directions, len(net.theta)))
        # One variant per iteration: the rewards' spread, which scales the step, is then of
        # the directions alone, not of the variants' different difficulty.
        variant = envs[int(rng.integers(len(envs)))]
        returns = np.array([[episode(variant, net.mlp(net.theta + sign * noise * d, env, mean, std), 0)
                             for sign in (1.0, -1.0)] for d in deltas])
        best = np.argsort(returns.max(axis=1))[::-1][:top]
        spread = returns[best].std()
        if spread > 0.0:
            net.theta = net.theta + step_size / (top * spread) * ((returns[best, 0] - returns[best, 1]) @ deltas[best])
        if it % 10 == 0 or it == iterations - 1:
            policy = net.mlp(net.theta, env, mean, std)
            history.append(float(np.mean([episode(e, policy, 0) for e in envs])))
            report(f"iteration {it + 1:4d}/{iterations}: return {history[-1]:9.3f}")
    return net.mlp(net.theta, env, mean, std), history


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--iterations", type=int, default=200)
    parser.add_argument("--directions", type=int, default=8, help="random directions per iteration")
    parser.add_argument("--top", type=int, default=4, help="the best directions each step follows")
    parser.add_argument("--step-size", type=float, default=0.03)
    parser.add_argument("--noise", type=float, default=0.05, help="the perturbations' size")
    parser.add_argument("--hidden", type=int, default=8, help="tanh units of the hidden layer")
    parser.add_argument("--duration", type=float, default=3.0, help="seconds of each training episode")
    parser.add_argument("--variants", type=int, default=8, help="step times and heights trained on")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", type=Path, default=HERE / "policy.npz")
    args = parser.parse_args()
    started = time.perf_counter()
    policy, history = train(iterations=args.iterations, directions=args.directions, top=args.top,
                            step_size=args.step_size, noise=args.noise, hidden=args.hidden,
                            duration=args.duration, variants_count=args.variants, seed=args.seed)
    policy.save(args.out)
    episodes = args.iterations * 2 * args.directions
    print(f"saved {args.out} after {episodes} episodes in {time.perf_counter() - started:.0f} s "
          f"(return {history[0]:.3f} -> {history[-1]:.3f})")


if __name__ == "__main__":
    main()
