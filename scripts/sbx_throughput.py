#!/usr/bin/env python3
"""Env steps/s of SBX's SAC (the JAX implementation of Stable-Baselines3) in OPAC's
configuration on Hopper-v5 (Table 4: 512 x 2 networks, three critics, policy delay 2,
batch 256), for the comparison in results/throughput/ (hand-run; never by the tests).

    python3 scripts/sbx_throughput.py [--steps 200] [--seed 0] [--all-threads]

It makes a throwaway virtual environment under /tmp with pinned versions from the
Python package index (sbx-rl, its jax and flax, gymnasium[mujoco] 1.4.0, mujoco 3.17.0),
re-executes itself there, fills the replay buffer with 5,000 random steps, runs 50
training steps (XLA compiles the update there), then times `--steps` training steps
(act, env step, store, one update) and prints one JSON line. XLA is held to one thread
so that it runs under the resources of `opac bench --threads 1` (pin the process to one
CPU too, taskset -c 0), unless `--all-threads` leaves XLA its defaults.
"""

import json
import os
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from sb3_venv import ensure_venv  # noqa: E402

VENV = "/tmp/opac-sbx-venv"
PINS = ["sbx-rl==0.28.0", "jax==0.10.2", "jaxlib==0.10.2", "gymnasium[mujoco]==1.4.0", "mujoco==3.17.0"]
ONE_THREAD = {"XLA_FLAGS": "--xla_cpu_multi_thread_eigen=false intra_op_parallelism_threads=1"}


def main():
    import argparse

    p = argparse.ArgumentParser()
    p.add_argument("--steps", type=int, default=200)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--all-threads", action="store_true", help="leave XLA its default threads")
    a = p.parse_args()

    import gymnasium as gym
    import jax
    from sbx import SAC

    fill, warmup = 5000, 50
    model = SAC(
        "MlpPolicy",
        gym.make("Hopper-v5"),
        learning_rate=3e-4,
        buffer_size=1_000_000,
        learning_starts=fill,
        batch_size=256,
        tau=0.005,
        gamma=0.99,
        train_freq=1,
        gradient_steps=1,
        policy_delay=2,
        policy_kwargs=dict(net_arch=[512, 512], n_critics=3),
        seed=a.seed,
        verbose=0,
    )
    model.learn(total_timesteps=fill + warmup)
    start = time.perf_counter()
    model.learn(total_timesteps=a.steps, reset_num_timesteps=False)
    seconds = time.perf_counter() - start
    print(
        json.dumps(
            {
                "impl": "sbx",
                "sbx_version": __import__("sbx").__version__,
                "jax_version": jax.__version__,
                "devices": [str(d) for d in jax.devices()],
                "steps": a.steps,
                "seconds": seconds,
                "env_steps_per_s": a.steps / seconds,
            }
        )
    )


if __name__ == "__main__":
    ensure_venv(__file__, VENV, PINS, None if "--all-threads" in sys.argv else ONE_THREAD)
    main()
