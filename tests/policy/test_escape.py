"""Tests of the stall escape: when it takes a side and for how long, that it leaves a follower
that closes alone, that its two implementations agree step for step, how a model card and the
follower's policy carry it, and that it clears the shipped model's stalls in ``swarm eval``."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from swarm.config import ConfigError
from swarm.learn.config import TrainConfig
from swarm.learn.evaluate import EvalConfig, model_train_config, run_eval
from swarm.learn.setup import model_card_base
from swarm.policy.base import Scene
from swarm.policy.dqn import DQNPolicy
from swarm.policy.escape import EscapeParams, StallEscape, StallEscapes, target_heading
from swarm.policy.modelio import ModelError, load_model, save_model
from swarm.policy.registry import models_dir
from swarm.robot import RobotSpec

P = EscapeParams(window_steps=10, min_progress=0.02, hold_steps=6)
ALL = list(range(8))


def dither(step: int) -> list[float]:
    """Values that prefer heading 1 (45 deg) on even steps and 7 (-45 deg) on odd ones, each
    heading's value falling with its angle from the preferred one: the two sides of a blocked
    heading 0 in turn, as at a stall."""
    best = 1 if step % 2 == 0 else 7
    return [-float(min((a - best) % 8, (best - a) % 8)) for a in range(8)]


def test_a_follower_that_stops_closing_keeps_to_one_side_then_to_the_other() -> None:
    """Target straight ahead at a fixed 1 m, heading 0 unsafe. For 10 steps it dithers as its
    values say; at the 11th the window shows no progress and it keeps to the side it chose
    then (step 10: heading 1, anticlockwise) for 6 steps; a full window after the stall's
    step (11 steps on) it stalls again and keeps to the other side."""
    escape = StallEscape(P)
    safe = [a for a in ALL if a != 0]
    actions = [escape.choose((1.0, 0.0), dither(t), safe) for t in range(40)]
    assert actions[:10] == [1, 7] * 5
    assert actions[10:16] == [1] * 6  # anticlockwise only: 1 is the best there at every step
    assert actions[16:21] == [1, 7, 1, 7, 1]  # the hold is over
    assert actions[21:27] == [7] * 6  # the second stall: clockwise
    assert actions[27:32] == [7, 1, 7, 1, 7]
    assert actions[32:38] == [1] * 6  # and back


def test_a_follower_that_closes_or_whose_way_is_open_is_left_alone() -> None:
    """No escape where the distance falls by more than 0.02 m in 10 steps, nor where it does
    not but the target heading is safe (the policy may be waiting for a way to open)."""
    closing, open_way = StallEscape(P), StallEscape(P)
    blocked = [a for a in ALL if a != 2]  # the target is at +90 deg: heading 2
    for t in range(200):
        d = 1.5 - 0.0021 * t  # 0.021 m in 10 steps: just over the progress asked for
        want = 1 if t % 2 == 0 else 7
        assert closing.choose((0.0, d), dither(t), blocked) == want
        assert open_way.choose((0.0, 1.0), dither(t), ALL) == want


def test_no_safe_heading_on_its_side_leaves_the_policy_s_choice() -> None:
    escape = StallEscape(P)
    for _ in range(10):
        escape.choose((1.0, 0.0), dither(0), [1, 7])
    # the stall picks side +1 (heading 1 was chosen); then only 7 and 6 are safe
    assert escape.choose((1.0, 0.0), dither(0), [1, 7]) == 1
    assert escape.choose((1.0, 0.0), dither(0), [6, 7]) == 7


def test_the_target_heading_is_the_nearest_action_direction() -> None:
    for a in range(8):
        ang = a * math.pi / 4
        for off in (-0.3, 0.0, 0.3):
            assert target_heading(math.cos(ang + off), math.sin(ang + off)) == a


def test_the_vector_escape_is_the_one_robot_escape_step_for_step() -> None:
    """64 robots, 600 steps: random values and masks, targets that close, stall, and jump
    (a new episode, where the vector is reset as the one-robot escape is)."""
    rng = np.random.default_rng(7)
    n = 64
    vec = StallEscapes(P, n)
    one = [StallEscape(P) for _ in range(n)]
    pos = rng.uniform(-1.5, 1.5, (n, 2))
    engaged = 0
    for _ in range(600):
        fresh = rng.random(n) < 0.01
        pos[fresh] = rng.uniform(-1.5, 1.5, (int(fresh.sum()), 2))
        stuck = rng.random(n) < 0.7
        pos[~stuck] *= 0.97
        pos += rng.normal(0.0, 0.002, (n, 2))
        q = rng.normal(size=(n, 8))
        mask = rng.random((n, 8)) < 0.6
        mask[np.arange(n), rng.integers(0, 8, n)] = True
        vec.reset(fresh)
        for i in np.flatnonzero(fresh):
            one[i].reset()
        got = vec.choose(pos, q, mask)
        for i in range(n):
            allowed = [a for a in range(8) if mask[i, a]]
            want = one[i].choose((float(pos[i, 0]), float(pos[i, 1])), q[i].tolist(), allowed)
            assert got[i] == want
        engaged += int((vec._left > 0).sum())
    assert engaged > 1000  # the escape was on for much of the run


def test_the_card_carries_the_escape_and_refuses_a_bad_one(tmp_path: Path) -> None:
    p = EscapeParams()
    assert EscapeParams.from_card(p.card()) == p
    assert EscapeParams.from_card(None) is None and EscapeParams.from_card(False) is None
    bad: list[Any] = [
        True,
        {"window_steps": 0},
        {"hold_steps": 2.5},
        {"min_progress_m": -0.01},
        {"min_progress_m": True},
        {"window": 80},
    ]
    for entry in bad:
        with pytest.raises(ValueError, match="escape"):
            EscapeParams.from_card(entry)
    reach, keep = TrainConfig(model="reach"), TrainConfig(model="keep")
    assert model_card_base(reach)["escape"] == p.card()
    assert model_card_base(keep)["escape"] is False
    assert model_card_base(TrainConfig(model="reach", escape=False))["escape"] is False
    params, card = load_model(models_dir() / "reach.safetensors")
    assert card["escape"] == p.card()
    assert model_train_config(card, "reach").escape
    assert not model_train_config({**card, "escape": False}, "reach").escape
    with pytest.raises(ModelError, match="card 'escape'"):
        DQNPolicy((params, {**card, "escape": {"hold_steps": 0}}))
    broken = tmp_path / "broken.safetensors"
    save_model(broken, params, {**card, "escape": {"hold_steps": 0}})
    with pytest.raises(ConfigError, match=r"^--model: card 'escape': escape 'hold_steps'"):
        run_eval(EvalConfig(model=str(broken), suite="reach", episodes=2))
    with pytest.raises(ConfigError, match=r"^--escape applies to --model"):
        EvalConfig(policy="tangent", escape=True)


def _scene(mode: str) -> Scene:
    """The target 1 m straight ahead (heading 0) of a follower, a cylinder 0.1 m ahead in the
    way (headings 7, 0 and 1 unsafe), the reference 0.3 m beyond the target; fed again and
    again, the follower makes no progress: a stall."""
    return Scene(
        reference=(1.3, 0.0),
        offset=(-0.3, 0.0),
        bodies=((1.3, 0.0), (0.1, 0.0)),
        radii=(0.0365, 0.03),
        static=(False, True),
        reference_index=0,
        reference_velocity=(0.0, 0.0),
        own_velocity=(0.0, 0.0),
        mode=mode,  # type: ignore[arg-type]
        robot=RobotSpec(),
    )


def test_the_follower_s_policy_escapes_in_the_reach_mode_only() -> None:
    """The shipped reach model fed one scene whose target never comes closer and whose target
    heading is unsafe; the network heads clockwise of it (heading 6). Its card's escape
    (120-tick window, 60-tick hold) keeps that side at the first stall (tick 120), and a window
    after it (121 ticks on) takes the other side for 60 ticks, then the network's heading
    again. The keep mode, and a reset (as when the follower loses its reference), forget the
    window; without the escape it heads clockwise throughout."""
    params, card = load_model(models_dir() / "reach.safetensors")
    escape = EscapeParams.from_card(card["escape"])
    assert escape == EscapeParams(window_steps=120, min_progress=0.02, hold_steps=60)
    plain = DQNPolicy((params, {**card, "escape": False}))
    policy = DQNPolicy((params, card))
    reach, keep = _scene("reach"), _scene("keep")
    assert [plain.act_scene(reach) for _ in range(400)] == [6] * 400
    assert [policy.act_scene(reach) for _ in range(240)] == [6] * 240
    assert [policy.act(keep.observation()) for _ in range(3)] == [plain.act_scene(keep)] * 3
    assert [policy.act_scene(reach) for _ in range(240)] == [6] * 240  # the window forgotten
    policy.reset()
    ticks = [policy.act_scene(reach) for _ in range(400)]
    assert ticks[:241] == [6] * 241
    assert len(set(ticks[241:301])) == 1 and ticks[241] in (2, 3)  # anticlockwise, safe
    assert ticks[301:] == [6] * 99
    # held: 60 in each of the two windows before the reset, 60 + 60 + 38 after it
    assert policy.escape_ticks == 60 + 60 + 60 + 60 + 38 and plain.escape_ticks == 0


def test_the_shipped_model_stalls_less_with_its_escape() -> None:
    """Seed 10, 1 000 episodes: 3 time-outs stall without the escape, none with it
    (docs/learning.md, "The stall escape"); the figures are deterministic."""
    base: dict[str, Any] = dict(
        model=str(models_dir() / "reach.safetensors"), suite="reach", episodes=1000, seed=10
    )
    with_it = run_eval(EvalConfig(**base))
    without = run_eval(EvalConfig(**base, escape=False))
    assert without["timeout_stalled_rate"] >= 0.002
    assert with_it["timeout_stalled_rate"] <= 0.001
    assert with_it["collision_rate"] == 0.0 and "escape" not in with_it
    assert without["escape"] is False
