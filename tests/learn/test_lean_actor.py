"""An actor needs numpy and Zenoh only: with torch made unimportable, it still builds its env,
acts with a learner's parameters and produces prioritized experience."""

from __future__ import annotations

import subprocess
import sys

SCRIPT = """
import sys
sys.modules["torch"] = None  # any import of torch now raises ImportError
import numpy as np
import agents.actor  # the actor process's entry point
from swarm.learn.actor import Actor, ActorConfig
from swarm.learn.config import TrainConfig, with_preset
from swarm.learn.numpy_mlp import init_params
from swarm.learn.setup import make_env
cfg = with_preset(TrainConfig(n_envs=8))
env = make_env(cfg, 8, seed=1)
actor = Actor(env, ActorConfig(batch_transitions=64), seed=1)
params = init_params(env.observation_size, (64, 64), 8, seed=0)
assert actor.fits(params)
actor.set_params(params, 3)
batch = actor.collect()
assert batch["obs"].shape[1] == env.observation_size and (batch["priority"] > 0).all()
print("ok", len(batch["action"]))
"""


def test_an_actor_runs_without_torch() -> None:
    proc = subprocess.run(
        [sys.executable, "-c", SCRIPT], capture_output=True, text=True, timeout=120
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert proc.stdout.startswith("ok ")
