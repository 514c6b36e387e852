"""The learned follower policy: a trained Q-network evaluated with numpy (no torch).

A model is the pair written by :func:`swarm.learn.modelio.save_model`: float32 weights
``fc0.weight`` (h0, d), ``fc0.bias`` (h0,), ``fc1.weight`` (h1, h0), ... and a card whose
``state`` (``"paper"`` | ``"extended"``) and ``encoding`` (``"polar"`` | ``"cartesian"``) say how
an :class:`~swarm.policy.base.Observation` becomes the network input (through
:func:`swarm.policy.features.features_of` and :func:`~swarm.policy.features.encode`, the same
code the training environment uses). The action is the argmax of the Q-values (ties to the lowest
index, as in training).

Importing this module does not import torch (a test checks it): robot processes stay light.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from swarm.geometry import N_ACTIONS
from swarm.learn.modelio import ModelError, load_model
from swarm.policy.base import Observation
from swarm.policy.features import ENCODINGS, STATE_KINDS, encode, features_of, state_size

F32 = NDArray[np.float32]
Layers = list[tuple[F32, F32]]


def mlp_layers(params: Mapping[str, NDArray[Any]]) -> Layers:
    """The (weight (out, in), bias (out,)) pairs of ``params``, input layer first, as float32.

    Raises:
        ModelError: no ``fc0``, a weight without its bias, shapes that do not chain, or
            parameters other than ``fc{i}.weight`` / ``fc{i}.bias``.
    """
    layers: Layers = []
    while f"fc{len(layers)}.weight" in params:
        i = len(layers)
        if f"fc{i}.bias" not in params:
            raise ModelError(f"fc{i}.bias is missing")
        w = np.asarray(params[f"fc{i}.weight"], dtype=np.float32)
        b = np.asarray(params[f"fc{i}.bias"], dtype=np.float32)
        if w.ndim != 2 or b.shape != (w.shape[0],):
            raise ModelError(f"fc{i}: weight {w.shape} and bias {b.shape} do not match")
        if layers and layers[-1][0].shape[0] != w.shape[1]:
            raise ModelError(f"fc{i}.weight {w.shape} does not take fc{i - 1}'s output")
        layers.append((w, b))
    if not layers:
        raise ModelError("no layers: fc0.weight is missing")
    extra = set(params) - {f"fc{i}.{k}" for i in range(len(layers)) for k in ("weight", "bias")}
    if extra:
        raise ModelError(f"unexpected parameters {sorted(extra)}")
    return layers


def _forward(layers: Layers, x: NDArray[Any]) -> F32:
    h = np.asarray(x, dtype=np.float32)
    last = len(layers) - 1
    for i, (w, b) in enumerate(layers):
        h = h @ w.T
        h += b
        if i < last:
            np.maximum(h, 0.0, out=h)
    return h


def mlp_forward(params: Mapping[str, NDArray[Any]], x: ArrayLike) -> F32:
    """Q-values of the network ``params`` for inputs ``x``: (..., d) -> (..., n_actions).

    Linear-ReLU-...-Linear in float32, the layer order of the ``fc{i}`` names.
    """
    return _forward(mlp_layers(params), np.asarray(x))


class DQNPolicy:
    """A follower policy from a trained model: greedy on the numpy Q-network.

    ``DQNPolicy(path)`` loads ``<name>.safetensors`` and ``<name>.json``;
    ``DQNPolicy((params, card))`` uses them as given. The card must name ``state`` and
    ``encoding``; the network's input must be ``state_size(state)`` wide and its output
    :data:`~swarm.geometry.N_ACTIONS` (8). Every problem is a :class:`ModelError`.
    """

    def __init__(
        self,
        model: Path | str | tuple[Mapping[str, NDArray[Any]], Mapping[str, Any]],
        name: str | None = None,
    ) -> None:
        if isinstance(model, tuple):
            params, card = model
            source = "<given>"
        else:
            params, card = load_model(model)
            source = str(model)
        state = card.get("state")
        encoding = card.get("encoding")
        if state not in STATE_KINDS:
            raise ModelError(f"{source}: card 'state' must be one of {STATE_KINDS}, got {state!r}")
        if encoding not in ENCODINGS:
            raise ModelError(
                f"{source}: card 'encoding' must be one of {ENCODINGS}, got {encoding!r}"
            )
        layers = mlp_layers(params)
        for i, (w, b) in enumerate(layers):
            if not (np.all(np.isfinite(w)) and np.all(np.isfinite(b))):
                raise ModelError(f"{source}: fc{i} has non-finite values")
        d_in, d_out = layers[0][0].shape[1], layers[-1][0].shape[0]
        if d_in != state_size(state):
            raise ModelError(
                f"{source}: input size {d_in}, state {state!r} has {state_size(state)}"
            )
        if d_out != N_ACTIONS:
            raise ModelError(f"{source}: {d_out} outputs, expected {N_ACTIONS} actions")
        self.state: str = state
        """Raw state kind the model was trained on."""
        self.encoding: str = encoding
        """Encoding of the network input."""
        self.card: dict[str, Any] = dict(card)
        """The model card."""
        self._layers = layers
        self.name = name or str(card.get("name") or "dqn")

    def features(self, obs: Observation) -> F32:
        """The network input for ``obs``, shape (state_size,), float32."""
        return encode(features_of(obs, self.state), self.encoding)

    def q_values(self, obs: Observation) -> F32:
        """Q-values of the 8 actions in ``obs``, shape (8,)."""
        return _forward(self._layers, self.features(obs))

    def act(self, obs: Observation) -> int:
        """Greedy action 0..7 (heading ``index * pi/4``)."""
        return int(np.argmax(self.q_values(obs)))

    def reset(self) -> None:
        """Nothing to forget: the policy is stateless."""
