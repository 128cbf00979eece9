"""Gymnasium's Pendulum-v1, stepped with recorded actions, as JSON on stdout: the fixture
that tests/custom_task.rs replays through examples/custom_task/pendulum.rs.

Run by scripts/record-pendulum.sh in a throwaway venv with gymnasium 1.4.0; never by a test.
Each episode starts from `reset(seed)`; its state (theta, theta-dot) is recorded, since
numpy's generator is not ours, and so is every step: the action (some beyond the torque
bound, to exercise the clip), the float32 observation, the reward, both end flags and the
state after it, until the time limit truncates the episode.
"""

import json
import sys

import gymnasium as gym
import numpy as np


def episode(env, seed, actions):
    env.reset(seed=seed)
    th, thdot = env.unwrapped.state
    record = {"seed": seed, "state": [float(th), float(thdot)], "steps": []}
    for a in actions:
        obs, reward, terminated, truncated, _ = env.step(np.array([a], dtype=np.float64))
        th, thdot = env.unwrapped.state
        record["steps"].append(
            {
                "action": float(a),
                "obs": [float(x) for x in obs],
                "reward": float(reward),
                "terminated": bool(terminated),
                "truncated": bool(truncated),
                "state": [float(th), float(thdot)],
            }
        )
        if terminated or truncated:
            break
    return record


def main():
    env = gym.make("Pendulum-v1")
    horizon = env.spec.max_episode_steps
    rng = np.random.default_rng(20261222)
    plans = {
        # Uniform torques up to 1.5 times the bound: the clip at +-2 is exercised.
        0: rng.uniform(-3.0, 3.0, size=horizon),
        1: rng.uniform(-2.0, 2.0, size=horizon),
        # No torque: the pendulum swings freely, and the speed clip at 8 is reached.
        2: np.zeros(horizon),
        # Full torque one way: it spins, and theta leaves [-pi, pi).
        3: np.full(horizon, 2.0),
    }
    out = {
        "gymnasium": gym.__version__,
        "numpy": np.__version__,
        "max_episode_steps": horizon,
        "episodes": [episode(env, seed, plan) for seed, plan in plans.items()],
    }
    json.dump(out, sys.stdout, separators=(",", ":"))
    sys.stdout.write("\n")


if __name__ == "__main__":
    main()
