"""Tests of the Double-DQN target, the Q-network and the learner (both engines)."""

from __future__ import annotations

import dataclasses
import pickle

import numpy as np
import pytest
import torch

from swarm.learn.ddqn import (
    DDQNConfig,
    DDQNLearner,
    QNetwork,
    ddqn_targets,
)
from swarm.learn.numpy_mlp import ddqn_targets_np, init_params, param_names
from swarm.learn.replay import Batch, PrioritizedReplay
from swarm.policy.dqn import mlp_forward

ENGINES = ("fused", "autograd")

# ------------------------------------------------------------------------- the DDQN target


def test_ddqn_target_chooses_with_online_and_values_with_target() -> None:
    # Online prefers action 1, the target network prefers action 0.
    q_online = np.array([[1.0, 5.0, 2.0], [0.0, -1.0, 3.0]])
    q_target = np.array([[10.0, 0.5, 3.0], [7.0, 8.0, -2.0]])
    reward = np.array([1.0, 2.0])
    discount = np.array([0.9, 0.5])
    y = ddqn_targets(q_online, q_target, reward, discount)
    # Double DQN: Q_target at the online argmax (1 and 2).
    assert y == pytest.approx([1.0 + 0.9 * 0.5, 2.0 + 0.5 * -2.0])
    # Not the DQN target (max of the target net) nor the online net's own value.
    assert y[0] != pytest.approx(1.0 + 0.9 * 10.0)
    assert y[0] != pytest.approx(1.0 + 0.9 * 5.0)
    yt = ddqn_targets(
        torch.tensor(q_online), torch.tensor(q_target), torch.tensor(reward), torch.tensor(discount)
    )
    assert isinstance(yt, torch.Tensor)
    assert yt.numpy() == pytest.approx(y)


def test_ddqn_target_does_not_bootstrap_on_termination() -> None:
    q = np.array([[100.0, 200.0], [3.0, 4.0]])
    y = ddqn_targets(q, q + 1, np.array([1.5, -2.0]), np.array([0.0, 0.0]))
    assert y == pytest.approx([1.5, -2.0])
    t = torch.tensor(q, dtype=torch.float32)
    yt = ddqn_targets(t, t + 1, torch.tensor([1.5, -2.0]), torch.zeros(2))
    assert yt.tolist() == pytest.approx([1.5, -2.0])


def test_torch_and_numpy_twins_agree_on_random_inputs() -> None:
    rng = np.random.default_rng(0)
    qo = rng.normal(size=(257, 8)).astype(np.float32)
    qo[:10, 3] = qo[:10, 5] = 9.0  # ties go to the lowest index in both
    qt = rng.normal(size=(257, 8)).astype(np.float32)
    r = rng.normal(size=257).astype(np.float32)
    d = np.where(rng.random(257) < 0.2, 0.0, 0.99**3).astype(np.float32)
    y_np = ddqn_targets_np(qo, qt, r, d)
    y_t = ddqn_targets(
        torch.from_numpy(qo), torch.from_numpy(qt), torch.from_numpy(r), torch.from_numpy(d)
    )
    assert y_t.numpy() == pytest.approx(y_np, abs=1e-6)
    assert y_np[:10] == pytest.approx(r[:10] + d[:10] * qt[:10, 3], abs=1e-6)


def test_masked_ddqn_target_chooses_among_the_allowed_next_actions() -> None:
    q_online = np.array([[1.0, 5.0, 2.0], [0.0, -1.0, 3.0]])
    q_target = np.array([[10.0, 0.5, 3.0], [7.0, 8.0, -2.0]])
    reward = np.array([1.0, 2.0])
    discount = np.array([0.9, 0.5])
    # The online favourites (1 and 2) are unsafe: the argmax falls to 2 and 0.
    mask = np.array([[True, False, True], [True, True, False]])
    y = ddqn_targets(q_online, q_target, reward, discount, mask)
    assert y == pytest.approx([1.0 + 0.9 * 3.0, 2.0 + 0.5 * 7.0])
    yt = ddqn_targets(
        torch.tensor(q_online),
        torch.tensor(q_target),
        torch.tensor(reward),
        torch.tensor(discount),
        torch.tensor(mask),
    )
    assert yt.numpy() == pytest.approx(y)
    # An all-allowed mask is the plain target; no bootstrap on termination either way.
    assert ddqn_targets(q_online, q_target, reward, discount, np.ones((2, 3), bool)) == (
        pytest.approx(ddqn_targets(q_online, q_target, reward, discount))
    )
    assert ddqn_targets(q_online, q_target, reward, 0 * discount, mask) == pytest.approx(reward)


@pytest.mark.parametrize("engine", ENGINES)
def test_a_masked_learner_reads_the_mask_from_the_next_states(engine: str) -> None:
    from swarm.learn.numpy_mlp import NumpyDDQN

    rng = np.random.default_rng(7)
    cfg = DDQNConfig(obs_size=16, masked=True, engine=engine, target_update="soft", lr=1e-3)
    learner = DDQNLearner(cfg)
    reference = NumpyDDQN(cfg)
    for _ in range(5):
        batch = random_batch(rng, obs_size=16)
        mask = rng.random((64, 8)) < 0.5
        mask[np.arange(64), rng.integers(0, 8, 64)] = True
        batch.next_obs[:, 8:] = mask
        q_next_online = learner.q_values(batch.next_obs)
        q_next_target = mlp_forward(learner.target_params(), batch.next_obs)
        want = ddqn_targets_np(q_next_online, q_next_target, batch.reward, batch.discount, mask)
        q_sa = learner.q_values(batch.obs)[np.arange(64), batch.action]
        result = learner.update(batch)
        assert result.td_error == pytest.approx(want - q_sa, abs=1e-4)
        assert reference.update(batch).td_error == pytest.approx(result.td_error, abs=1e-4)
    with pytest.raises(ValueError, match="mask"):
        DDQNConfig(obs_size=8, masked=True)


@pytest.mark.parametrize("engine", ENGINES)
def test_advantage_learning_lowers_the_target_by_alpha_times_the_action_gap(engine: str) -> None:
    """The target of (s, a) loses alpha * (max over the shield's actions in s of Q_target(s, .)
    - Q_target(s, a)); the numpy reference agrees, and alpha 0 is plain Double DQN."""
    from swarm.learn.numpy_mlp import NumpyDDQN, action_gap_np

    rng = np.random.default_rng(11)
    alpha = 0.6
    cfg = DDQNConfig(
        obs_size=16, masked=True, engine=engine, target_update="soft", lr=1e-3, advantage=alpha
    )
    learner, reference = DDQNLearner(cfg), NumpyDDQN(cfg)
    for _ in range(5):
        batch = random_batch(rng, obs_size=16)
        for states in (batch.obs, batch.next_obs):
            mask = rng.random((64, 8)) < 0.5
            mask[np.arange(64), rng.integers(0, 8, 64)] = True
            states[:, 8:] = mask
        mask_s = batch.obs[:, 8:] > 0.5
        target = learner.target_params()
        plain = ddqn_targets_np(
            learner.q_values(batch.next_obs),
            mlp_forward(target, batch.next_obs),
            batch.reward,
            batch.discount,
            batch.next_obs[:, 8:] > 0.5,
        )
        q_target_s = mlp_forward(target, batch.obs)
        gap = action_gap_np(q_target_s, batch.action, mask_s)
        allowed = np.where(mask_s, q_target_s, -np.inf).max(axis=1)
        taken = q_target_s[np.arange(64), batch.action]
        assert gap == pytest.approx(np.maximum(allowed - taken, 0.0))
        assert (gap >= 0).all() and (gap > 0).any()
        q_sa = learner.q_values(batch.obs)[np.arange(64), batch.action]
        result = learner.update(batch)
        assert result.td_error == pytest.approx(plain - alpha * gap - q_sa, abs=1e-4)
        assert reference.update(batch).td_error == pytest.approx(result.td_error, abs=1e-4)
    for bad in (-0.1, 1.0):
        with pytest.raises(ValueError, match="advantage"):
            DDQNConfig(obs_size=8, advantage=bad)


# --------------------------------------------------------------------------- the network


def test_qnetwork_layout_and_param_names() -> None:
    net = QNetwork(8, (64, 64), 8)
    assert list(net.state_dict()) == param_names(3)
    assert param_names(3) == [
        "fc0.weight",
        "fc0.bias",
        "fc1.weight",
        "fc1.bias",
        "fc2.weight",
        "fc2.bias",
    ]
    assert net(torch.zeros(5, 8)).shape == (5, 8)
    learner = DDQNLearner(DDQNConfig(obs_size=10))
    params = learner.params()
    assert list(params) == param_names(3)
    shapes = {k: v.shape for k, v in params.items()}
    assert shapes == {
        "fc0.weight": (64, 10),
        "fc0.bias": (64,),
        "fc1.weight": (64, 64),
        "fc1.bias": (64,),
        "fc2.weight": (8, 64),
        "fc2.bias": (8,),
    }
    assert all(v.dtype == np.float32 for v in params.values())


@pytest.mark.parametrize("engine", ENGINES)
def test_params_load_params_and_q_values(engine: str) -> None:
    a = DDQNLearner(DDQNConfig(obs_size=8, seed=1, engine=engine))
    b = DDQNLearner(DDQNConfig(obs_size=8, seed=2, engine=engine))
    x = np.random.default_rng(0).normal(size=(7, 8)).astype(np.float32)
    assert not np.allclose(a.q_values(x), b.q_values(x))
    b.load_params(a.params())
    assert np.array_equal(a.q_values(x), b.q_values(x))
    assert a.q_values(x).shape == (7, 8)
    assert all(np.array_equal(b.target_params()[k], v) for k, v in a.params().items())
    # A copy: changing what params() returned changes nothing.
    p = a.params()
    p["fc0.bias"][:] = 42.0
    assert not np.any(a.params()["fc0.bias"] == 42.0)
    bad = a.params()
    bad["fc1.weight"] = np.zeros((3, 3), np.float32)
    with pytest.raises(ValueError, match=r"fc1\.weight"):
        b.load_params(bad)
    with pytest.raises(ValueError, match="missing"):
        b.load_params({"fc0.weight": a.params()["fc0.weight"]})


def test_same_seed_same_initial_weights_without_global_rng() -> None:
    torch.manual_seed(0)
    a = DDQNLearner(DDQNConfig(obs_size=8, seed=5)).params()
    torch.manual_seed(1)
    before = torch.get_rng_state()
    b = DDQNLearner(DDQNConfig(obs_size=8, seed=5, engine="autograd")).params()
    assert torch.equal(torch.get_rng_state(), before)  # torch's generator not even advanced
    assert all(np.array_equal(a[k], b[k]) for k in a)
    assert all(np.array_equal(a[k], v) for k, v in init_params(8, (64, 64), 8, seed=5).items())


# ----------------------------------------------------------------------------- updates


def random_batch(rng: np.random.Generator, n: int = 64, obs_size: int = 8) -> Batch:
    return Batch(
        obs=rng.normal(size=(n, obs_size)).astype(np.float32),
        action=rng.integers(0, 8, n),
        reward=rng.normal(size=n).astype(np.float32),
        next_obs=rng.normal(size=(n, obs_size)).astype(np.float32),
        discount=np.where(rng.random(n) < 0.2, 0.0, 0.99).astype(np.float32),
        weight=rng.uniform(0.2, 1.0, n).astype(np.float32),
        index=np.arange(n),
    )


@pytest.mark.parametrize("loss", ["mse", "huber"])
@pytest.mark.parametrize("clip", [10.0, 1e-3, 0.0])
def test_fused_and_autograd_engines_give_the_same_updates(loss: str, clip: float) -> None:
    rng = np.random.default_rng(0)
    base = DDQNConfig(
        obs_size=8, loss=loss, grad_clip=clip, target_update="soft", polyak=0.1, lr=1e-3
    )
    fused = DDQNLearner(base)
    plain = DDQNLearner(dataclasses.replace(base, engine="autograd"))
    for _ in range(10):
        batch = random_batch(rng)
        rf, rp = fused.update(batch), plain.update(batch)
        assert rf.loss == pytest.approx(rp.loss, rel=1e-5)
        assert rf.q_mean == pytest.approx(rp.q_mean, rel=1e-5, abs=1e-6)
        assert rf.grad_norm == pytest.approx(rp.grad_norm, rel=1e-5)
        assert rf.td_error == pytest.approx(rp.td_error, abs=1e-5)
    for k, v in plain.params().items():
        assert fused.params()[k] == pytest.approx(v, abs=1e-5), k
        assert fused.target_params()[k] == pytest.approx(plain.target_params()[k], abs=1e-5)
    assert fused.updates == plain.updates == 10


@pytest.mark.parametrize("engine", ENGINES)
def test_update_result_reports_the_weighted_loss_and_td_errors(engine: str) -> None:
    rng = np.random.default_rng(1)
    learner = DDQNLearner(DDQNConfig(obs_size=8, engine=engine))
    batch = random_batch(rng)
    x = np.concatenate([batch.obs, batch.next_obs])
    q = learner.q_values(x)
    q_next_target = q[64:]  # target == online before the first update
    y = batch.reward + batch.discount * q_next_target[np.arange(64), q[64:].argmax(1)]
    q_sa = q[np.arange(64), batch.action]
    result = learner.update(batch)
    assert result.td_error == pytest.approx(y - q_sa, abs=1e-5)
    assert result.td_error.dtype == np.float32 and result.td_error.shape == (64,)
    assert result.loss == pytest.approx(float(np.mean(batch.weight * (y - q_sa) ** 2)), rel=1e-5)
    assert result.q_mean == pytest.approx(float(q_sa.mean()), abs=1e-6)
    td = result.td_error.copy()
    learner.update(random_batch(rng))
    assert np.array_equal(result.td_error, td)  # not a view of a reused buffer


@pytest.mark.parametrize("engine", ENGINES)
def test_zero_weight_transitions_do_not_move_the_network(engine: str) -> None:
    rng = np.random.default_rng(2)
    cfg = DDQNConfig(obs_size=8, engine=engine, grad_clip=0.0)
    a, b = DDQNLearner(cfg), DDQNLearner(cfg)
    batch = random_batch(rng, 8)
    junk = random_batch(rng, 8)
    weight = np.r_[np.ones(4), np.zeros(4)].astype(np.float32)
    mixed = Batch(
        obs=np.r_[batch.obs[:4], junk.obs[:4]],
        action=np.r_[batch.action[:4], junk.action[:4]],
        reward=np.r_[batch.reward[:4], junk.reward[:4]],
        next_obs=np.r_[batch.next_obs[:4], junk.next_obs[:4]],
        discount=np.r_[batch.discount[:4], junk.discount[:4]],
        weight=weight,
        index=np.arange(8),
    )
    clean = dataclasses.replace(
        mixed,
        obs=np.r_[batch.obs[:4], batch.obs[:4]],
        action=np.r_[batch.action[:4], batch.action[:4]],
    )
    a.update(mixed)
    b.update(clean)
    for k, v in a.params().items():
        assert b.params()[k] == pytest.approx(v, abs=1e-7)


def test_hard_target_update_copies_every_period() -> None:
    rng = np.random.default_rng(3)
    for engine in ENGINES:
        cfg = DDQNConfig(obs_size=8, target_update="hard", target_period=3, engine=engine)
        learner = DDQNLearner(cfg)
        initial = learner.params()
        for step in range(1, 7):
            learner.update(random_batch(rng))
            online, target = learner.params(), learner.target_params()
            copied = step % 3 == 0
            for k in online:
                assert np.array_equal(target[k], online[k]) == copied, (engine, step, k)
                if step < 3:
                    assert np.array_equal(target[k], initial[k])


@pytest.mark.parametrize("engine", ENGINES)
def test_soft_target_update_is_polyak_averaging(engine: str) -> None:
    rng = np.random.default_rng(4)
    cfg = DDQNConfig(obs_size=8, target_update="soft", polyak=0.25, engine=engine)
    learner = DDQNLearner(cfg)
    for _ in range(3):
        before = learner.target_params()
        learner.update(random_batch(rng))
        online, after = learner.params(), learner.target_params()
        for k in online:
            assert after[k] == pytest.approx(0.75 * before[k] + 0.25 * online[k], abs=1e-6)
            assert not np.array_equal(after[k], online[k])


def uniform_batches(
    obs: np.ndarray,
    action: np.ndarray,
    reward: np.ndarray,
    next_obs: np.ndarray,
    discount: np.ndarray,
    n: int,
    rng: np.random.Generator,
) -> Batch:
    i = rng.integers(0, len(obs), n)
    return Batch(obs[i], action[i], reward[i], next_obs[i], discount[i], np.ones(n, np.float32), i)


@pytest.mark.parametrize("engine", ENGINES)
def test_learns_a_contextual_bandit(engine: str) -> None:
    # 3 one-hot contexts x 4 actions, no bootstrap: Q must become the reward table.
    table = np.array([[1.0, 0.0, -1.0, 0.5], [0.0, 2.0, 0.0, 0.0], [-0.5, -0.5, -0.5, 1.5]])
    grid_s, grid_a = np.meshgrid(np.arange(3), np.arange(4), indexing="ij")
    s, a = grid_s.ravel(), grid_a.ravel()
    obs = np.eye(3, dtype=np.float32)[s]
    reward = table[s, a].astype(np.float32)
    zeros = np.zeros(len(s), np.float32)
    cfg = DDQNConfig(obs_size=3, n_actions=4, hidden=(32, 32), lr=3e-3, engine=engine)
    learner = DDQNLearner(cfg)
    rng = np.random.default_rng(0)
    for _ in range(1500):
        learner.update(uniform_batches(obs, a, reward, obs, zeros, 32, rng))
    q = learner.q_values(np.eye(3, dtype=np.float32))
    assert q == pytest.approx(table, abs=0.05)


def mdp_q_star(gamma: float) -> np.ndarray:
    """Value iteration on the 2-state MDP of the test below."""
    q = np.zeros((2, 2))
    for _ in range(2000):
        v = q.max(axis=1)
        q = np.array([[0.0 + gamma * v[1], 0.5 + gamma * v[0]], [1.0, 0.0 + gamma * v[0]]])
    return q


def test_learns_a_two_state_mdp_with_bootstrapping() -> None:
    # s0 --a0, r=0--> s1;  s0 --a1, r=0.5--> s0;  s1 --a0, r=1--> terminal;  s1 --a1, r=0--> s0.
    gamma = 0.8
    q_star = mdp_q_star(gamma)
    obs = np.eye(2, dtype=np.float32)[[0, 0, 1, 1]]
    action = np.array([0, 1, 0, 1])
    reward = np.array([0.0, 0.5, 1.0, 0.0], np.float32)
    next_obs = np.eye(2, dtype=np.float32)[[1, 0, 1, 0]]
    discount = np.array([gamma, gamma, 0.0, gamma], np.float32)
    cfg = DDQNConfig(
        obs_size=2, n_actions=2, hidden=(32, 32), lr=2e-3, target_update="hard", target_period=100
    )
    learner = DDQNLearner(cfg)
    rng = np.random.default_rng(0)
    for _ in range(4000):
        learner.update(uniform_batches(obs, action, reward, next_obs, discount, 32, rng))
    q = learner.q_values(np.eye(2, dtype=np.float32))
    assert q == pytest.approx(q_star, abs=0.05 * np.abs(q_star).max())
    assert np.array_equal(q.argmax(axis=1), q_star.argmax(axis=1))


def test_learner_trains_from_the_prioritized_replay() -> None:
    rng = np.random.default_rng(5)
    replay = PrioritizedReplay(1000, 8, seed=0)
    b = random_batch(rng, 500)
    replay.add(b.obs, b.action, b.reward, b.next_obs, b.discount)
    learner = DDQNLearner(DDQNConfig(obs_size=8))
    for _ in range(5):
        batch = replay.sample(64, beta=0.5)
        result = learner.update(batch)
        replay.update_priorities(batch.index, np.abs(result.td_error))
    assert np.isfinite(result.loss) and learner.updates == 5


# -------------------------------------------------------------------------- checkpoints


@pytest.mark.parametrize(("src", "dst"), [(e, e) for e in ENGINES] + [("fused", "autograd")])
def test_checkpoint_round_trip_gives_identical_updates(src: str, dst: str) -> None:
    rng = np.random.default_rng(6)
    cfg = DDQNConfig(obs_size=8, target_update="hard", target_period=4)
    a = DDQNLearner(dataclasses.replace(cfg, engine=src))
    for _ in range(6):
        a.update(random_batch(rng))
    state = pickle.loads(pickle.dumps(a.state_dict()))
    assert all(isinstance(v, np.ndarray) for v in state["online"].values())
    b = DDQNLearner(dataclasses.replace(cfg, engine=dst, seed=99))
    b.load_state_dict(state)
    assert b.updates == 6
    exact = src == dst
    for _ in range(5):
        batch = random_batch(rng)
        ra, rb = a.update(batch), b.update(batch)
        if exact:
            assert ra.loss == rb.loss
            assert np.array_equal(ra.td_error, rb.td_error)
    for k, v in a.params().items():
        if exact:
            assert np.array_equal(b.params()[k], v)
            assert np.array_equal(b.target_params()[k], a.target_params()[k])
        else:
            assert b.params()[k] == pytest.approx(v, abs=1e-5)


def test_a_fresh_learner_differs_from_a_restored_one() -> None:
    # Guards the test above: without the optimizer state the next updates differ.
    rng = np.random.default_rng(7)
    cfg = DDQNConfig(obs_size=8)
    a = DDQNLearner(cfg)
    for _ in range(5):
        a.update(random_batch(rng))
    b = DDQNLearner(cfg)
    b.load_params(a.params())
    batch = random_batch(rng)
    a.update(batch)
    b.update(batch)
    assert not np.array_equal(a.params()["fc0.weight"], b.params()["fc0.weight"])


# ------------------------------------------------------------------------- config, preset


def test_the_learner_device_is_checked_with_a_one_line_error() -> None:
    import subprocess
    import sys

    from swarm.config import ConfigError
    from swarm.learn.config import TrainConfig
    from swarm.learn.ddqn import check_device

    assert check_device("cpu").type == "cpu"
    with pytest.raises(ConfigError, match="--device must be cpu, cuda or cuda:N"):
        check_device("tpu")
    with pytest.raises(ConfigError, match="--device must be cpu, cuda or cuda:N"):
        TrainConfig(device="gpu")
    learner = DDQNLearner(DDQNConfig(obs_size=8, device="cpu"))
    assert learner.device.type == "cpu"
    if torch.cuda.is_available():  # pragma: no cover - no GPU on the development machines
        return
    with pytest.raises(ConfigError, match="--device cuda: no CUDA device here"):
        DDQNLearner(DDQNConfig(obs_size=8, device="cuda"))
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "agents.learner",
            "--device",
            "cuda",
            "--connect",
            "tcp/127.0.0.1:9",
        ],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "--device cuda: no CUDA device here" in lines[0], proc.stderr
