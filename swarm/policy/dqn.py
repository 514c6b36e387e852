"""The learned follower policy: a trained Q-network evaluated with numpy (no torch).

A model is the pair written by :func:`swarm.policy.modelio.save_model`: float32 weights
``fc0.weight`` (h0, d), ``fc0.bias`` (h0,), ``fc1.weight`` (h1, h0), ... and a card whose
``state`` (``"paper"`` | ``"extended"``) and ``encoding`` (``"polar"`` | ``"cartesian"``) say how
an :class:`~swarm.policy.base.Observation` becomes the network input (through
:func:`swarm.policy.features.features_of` and :func:`~swarm.policy.features.encode`, the same
code the training environment uses). The action is the argmax of the Q-values (ties to the lowest
index, as in training). A card with a ``shield`` entry (a model trained with the safety shield,
:mod:`swarm.policy.shield`) makes the input the encoded state followed by the shield's mask of
the observation, and the action the best *safe* one (the masked argmax), as in training. A card
with an ``escape`` entry adds the stall escape of :mod:`swarm.policy.escape` in the reach mode
(the policy then keeps the few numbers it needs; :meth:`DQNPolicy.reset` forgets them).

Importing this module does not import torch (a test checks it): robot processes stay light.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from swarm.geometry import N_ACTIONS
from swarm.policy.base import Observation, Scene
from swarm.policy.escape import EscapeParams, StallEscape
from swarm.policy.features import (
    ENCODINGS,
    STATE_KINDS,
    encode,
    encoded_size,
    features_of,
    scene_features,
)
from swarm.policy.modelio import ModelError, load_model
from swarm.policy.shield import ShieldParams, scene_mask, shield_mask, with_mask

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
        # column-major, so that the forward pass's ``w.T`` is a C-contiguous (in, out) matrix:
        # BLAS's faster layout for a batch of inputs (about 8 % for the actor's 1 024)
        w = np.asfortranarray(params[f"fc{i}.weight"], dtype=np.float32)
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


def layers_forward(layers: Layers, x: NDArray[Any]) -> F32:
    """Q-values of the network of :func:`mlp_layers` ``layers`` for inputs ``x`` (..., d)."""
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
    return layers_forward(mlp_layers(params), np.asarray(x))


class DQNPolicy:
    """A follower policy from a trained model: greedy on the numpy Q-network.

    ``DQNPolicy(path)`` loads ``<name>.safetensors`` and ``<name>.json``;
    ``DQNPolicy((params, card))`` uses them as given. The card must name ``state`` and
    ``encoding``; the network's input must be ``encoded_size(state, encoding)`` wide (8
    more with a shield) and its output :data:`~swarm.geometry.N_ACTIONS` (8). Every problem
    is a :class:`ModelError`.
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
        shield = card.get("shield")
        try:
            self.shield: ShieldParams | None = (
                None if shield in (None, False) else ShieldParams.from_card(shield)
            )
            """The shield the model was trained with (None: none)."""
        except (TypeError, ValueError) as exc:
            raise ModelError(f"{source}: card 'shield': {exc}") from None
        try:
            self.escape: EscapeParams | None = EscapeParams.from_card(card.get("escape"))
            """The stall escape of the reach mode (None: none)."""
        except (TypeError, ValueError) as exc:
            raise ModelError(f"{source}: card 'escape': {exc}") from None
        self._escape = StallEscape(self.escape) if self.escape is not None else None
        layers = mlp_layers(params)
        for i, (w, b) in enumerate(layers):
            if not (np.all(np.isfinite(w)) and np.all(np.isfinite(b))):
                raise ModelError(f"{source}: fc{i} has non-finite values")
        d_in, d_out = layers[0][0].shape[1], layers[-1][0].shape[0]
        want = encoded_size(state, encoding) + (N_ACTIONS if self.shield is not None else 0)
        if d_in != want:
            what = f"state {state!r}" + (" with the shield" if self.shield is not None else "")
            raise ModelError(f"{source}: input size {d_in}, {what} has {want}")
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

    def safe_actions(self, obs: Observation) -> NDArray[np.bool_]:
        """The shield's safe headings in ``obs``, (8,) bool (all True without a shield)."""
        if self.shield is None:
            return np.ones(N_ACTIONS, dtype=bool)
        return shield_mask(obs, self.shield)

    def features(self, obs: Observation) -> F32:
        """The network input for ``obs``, shape (input size,), float32."""
        x = encode(features_of(obs, self.state), self.encoding)
        return x if self.shield is None else with_mask(x, self.safe_actions(obs))

    def q_values(self, obs: Observation) -> F32:
        """Q-values of the 8 actions in ``obs``, shape (8,)."""
        return layers_forward(self._layers, self.features(obs))

    def act(self, obs: Observation) -> int:
        """Greedy action 0..7 (heading ``index * pi/4``); with a shield the best safe one; with
        the escape, in the reach mode, its choice among them."""
        mask = self.safe_actions(obs)
        x = encode(features_of(obs, self.state), self.encoding)
        q = layers_forward(self._layers, x if self.shield is None else with_mask(x, mask))
        allowed = [a for a in range(N_ACTIONS) if mask[a]]
        return self._choose((float(obs.target[0]), float(obs.target[1])), obs.mode, q, allowed)

    def _choose(self, target: tuple[float, float], mode: str, q: F32, allowed: list[int]) -> int:
        """The best of ``allowed`` by ``q``, or the escape's choice in the reach mode (which it
        forgets in the keep mode)."""
        values = q.tolist()
        if self._escape is not None:
            if mode == "reach":
                return self._escape.choose(target, values, allowed)
            self._escape.reset()
        return max(allowed, key=values.__getitem__)

    def act_scene(self, scene: Scene) -> int:
        """:meth:`act` on ``scene.observation()``, the same action, in plain floats and one
        forward pass (the follower process's path: about a quarter of :meth:`act`'s CPU).

        Raises:
            ValueError: what :func:`~swarm.policy.base.build_observation` refuses.
        """
        scene.check()
        x = scene_features(scene, self.state, self.encoding)
        allowed: list[int] = list(range(N_ACTIONS))
        if self.shield is not None:
            mask = scene_mask(scene, self.shield)
            x.extend(1.0 if safe else 0.0 for safe in mask)
            allowed = [a for a in range(N_ACTIONS) if mask[a]]
        q = layers_forward(self._layers, np.array(x, dtype=np.float32))
        return self._choose(scene.target, scene.mode, q, allowed)

    @property
    def escape_ticks(self) -> int:
        """Ticks in which the stall escape kept to a side since the policy was made (0
        without one; :meth:`reset` does not clear it)."""
        return self._escape.held_ticks if self._escape is not None else 0

    def reset(self) -> None:
        """Forget the escape's distances and side (nothing without an escape)."""
        if self._escape is not None:
            self._escape.reset()
