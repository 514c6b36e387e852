"""The formation task through Gymnasium: the environment checker, spaces, seeds, auto-reset."""

from __future__ import annotations

import warnings

import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from swarm.learn.gym import ENV_IDS, FormationSingleEnv, FormationVectorEnv


@pytest.mark.parametrize("task", ["reach", "keep"])
def test_the_registered_env_passes_gymnasiums_checker(task: str) -> None:
    env = gymnasium.make(f"swarm.learn.gym:{ENV_IDS[task]}")
    assert env.observation_space.shape == (20,) and env.action_space.n == 8
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # the checker's warnings fail the test too
        check_env(env.unwrapped)
    env.close()


def test_a_seed_reproduces_an_episode_and_options_are_checked() -> None:
    def rollout(seed: int) -> list[float]:
        env = FormationSingleEnv("reach")
        obs, _ = env.reset(seed=seed)
        out = [float(obs.sum())]
        for a in [0, 1, 2, 3, 4, 5, 6, 7] * 5:
            obs, reward, terminated, truncated, _ = env.step(a)
            out.append(float(obs.sum()) + reward)
            if terminated or truncated:
                break
        return out

    assert rollout(11) == rollout(11) and rollout(11) != rollout(12)
    with pytest.raises(ValueError, match="reset options not supported: start"):
        FormationSingleEnv().reset(seed=0, options={"start": 1})
    with pytest.raises(ValueError, match="action must be an integer"):
        env = FormationSingleEnv()
        env.reset(seed=0)
        env.step(8)


def test_episodes_end_and_reset_starts_the_next() -> None:
    env = FormationSingleEnv("reach")
    obs, _ = env.reset(seed=3)
    ends = 0
    for _ in range(700):
        obs, _, terminated, truncated, info = env.step(int(env.action_space.sample()))
        assert env.observation_space.contains(obs)
        assert set(info) >= {"success", "collision", "target_distance", "episode_steps"}
        if terminated or truncated:
            assert info["episode_steps"] <= 300
            assert truncated == (info["episode_steps"] == 300 and not terminated)
            ends += 1
            obs, _ = env.reset()
            assert env.observation_space.contains(obs)
    assert ends >= 2


def test_the_vector_env_steps_every_episode_and_resets_in_the_same_step() -> None:
    env = FormationVectorEnv("reach", num_envs=8, seed=0)
    assert env.metadata["autoreset_mode"] == gymnasium.vector.AutoresetMode.SAME_STEP
    obs, _ = env.reset(seed=4)
    assert obs.shape == (8, 20) and env.observation_space.contains(obs)
    env.action_space.seed(0)
    ended = 0
    for _ in range(400):
        obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
        assert env.observation_space.contains(obs) and reward.shape == (8,)
        done = terminated | truncated
        assert (info["_final_obs"] == done).all()
        # Where an episode ended, obs is the next one's start and final_obs its last state.
        assert np.array_equal(info["final_obs"][~done], obs[~done])
        ended += int(done.sum())
    assert ended >= 8  # random headings mostly run to the 300-step limit
    env.close()
