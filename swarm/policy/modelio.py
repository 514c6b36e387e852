"""Trained models on disk: ``<name>.safetensors`` (the weights) and ``<name>.json`` (the card).

Numpy and safetensors only (``safetensors.numpy``): a robot process loads a model without torch.

- The weights file holds float32 tensors by name (``fc0.weight``, ``fc0.bias``, ...; see
  :func:`swarm.learn.numpy_mlp.param_names`) and the metadata ``format`` / ``format_version``.
- The card is the JSON object the trainer gives (the full training config, state and reward
  variant, steps, wall time, evaluation figures, commit, ...) plus what this module adds:
  ``format`` (``"swarm-mlp"``), ``format_version`` (:data:`FORMAT_VERSION`), ``tensors`` (name,
  shape and dtype of each tensor, in layer order) and ``layout`` (how to read them).

Both files are written to a temporary name and renamed, so a reader never sees half a model.
Every problem on loading is a :class:`ModelError` that names the file.
"""

from __future__ import annotations

import json
import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray
from safetensors.numpy import load_file, save_file

FORMAT = "swarm-mlp"
"""Value of ``format`` in the card and the weights' metadata."""

FORMAT_VERSION = 1
"""Version of this file layout; :func:`load_model` rejects any other."""

LAYOUT = (
    "MLP: layer i has fc{i}.weight (out, in) and fc{i}.bias (out,), float32; "
    "h_{i+1} = relu(h_i @ fc{i}.weight.T + fc{i}.bias) for every layer but the last, which is "
    "linear and gives one Q-value per action; h_0 is the encoded state"
)
"""The card's ``layout`` text."""

RESERVED = ("format", "format_version", "tensors", "layout")
"""Card keys this module writes (any given values are replaced)."""

Params = dict[str, NDArray[np.float32]]


class ModelError(ValueError):
    """A model file or card is missing, malformed or inconsistent."""


def model_paths(path: Path | str) -> tuple[Path, Path]:
    """The (weights, card) paths of a model given as ``<name>``, ``<name>.safetensors`` or
    ``<name>.json``."""
    p = Path(path)
    if p.suffix in (".safetensors", ".json"):
        p = p.with_suffix("")
    return p.with_name(p.name + ".safetensors"), p.with_name(p.name + ".json")


def _atomic_write(path: Path, write: Any) -> None:
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        write(tmp)
        os.chmod(tmp, 0o644)  # temporary files are created private
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)


def save_model(
    path: Path | str, params: Mapping[str, NDArray[Any]], card: Mapping[str, Any]
) -> tuple[Path, Path]:
    """Write the weights and the card of a model; returns their paths.

    Args:
        path: ``<name>`` or ``<name>.safetensors``; the card goes to ``<name>.json`` beside it.
        params: tensors by name, in layer order; converted to float32; must be finite.
        card: JSON-serialisable model card (not modified); ``format``, ``format_version``,
            ``tensors`` and ``layout`` are added.

    Raises:
        ModelError: empty or non-finite parameters, or a card that is not JSON-serialisable.
    """
    weights_path, card_path = model_paths(path)
    if not params:
        raise ModelError("no parameters to save")
    tensors: Params = {}
    for name, value in params.items():
        arr = np.ascontiguousarray(value, dtype=np.float32)
        if not np.all(np.isfinite(arr)):
            raise ModelError(f"{name}: non-finite values, refusing to save")
        tensors[str(name)] = arr
    full = {k: v for k, v in card.items() if k not in RESERVED}
    full.update(
        format=FORMAT,
        format_version=FORMAT_VERSION,
        tensors=[
            {"name": k, "shape": list(v.shape), "dtype": "float32"} for k, v in tensors.items()
        ],
        layout=LAYOUT,
    )
    try:
        text = json.dumps(full, indent=2, allow_nan=False) + "\n"
    except (TypeError, ValueError) as exc:
        raise ModelError(f"model card is not JSON-serialisable: {exc}") from exc
    weights_path.parent.mkdir(parents=True, exist_ok=True)
    meta = {"format": FORMAT, "format_version": str(FORMAT_VERSION)}
    _atomic_write(weights_path, lambda p: save_file(tensors, str(p), metadata=meta))
    _atomic_write(card_path, lambda p: p.write_text(text))
    return weights_path, card_path


def load_card(path: Path | str) -> dict[str, Any]:
    """Read and check only the card of a model (``<name>``, ``.safetensors`` or ``.json``)."""
    _, card_path = model_paths(path)
    if not card_path.is_file():
        raise ModelError(f"model card not found: {card_path}")
    try:
        card = json.loads(card_path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ModelError(f"{card_path}: unreadable model card: {exc}") from exc
    if not isinstance(card, dict):
        raise ModelError(f"{card_path}: the model card must be a JSON object")
    if card.get("format") != FORMAT or card.get("format_version") != FORMAT_VERSION:
        raise ModelError(
            f"{card_path}: format {card.get('format')!r} version {card.get('format_version')!r},"
            f" expected {FORMAT!r} version {FORMAT_VERSION}"
        )
    tensors = card.get("tensors")
    if not (isinstance(tensors, list) and tensors and all(map(_is_tensor_entry, tensors))):
        raise ModelError(f"{card_path}: 'tensors' must list name and shape of each tensor")
    return card


def _is_tensor_entry(entry: Any) -> bool:
    if not isinstance(entry, dict) or not isinstance(entry.get("name"), str):
        return False
    shape = entry.get("shape")
    return isinstance(shape, list) and all(isinstance(n, int) and n >= 0 for n in shape)


def load_model(path: Path | str) -> tuple[Params, dict[str, Any]]:
    """Read a model written by :func:`save_model`: (params in the card's order, card).

    Raises:
        ModelError: a missing file, an unreadable file or card, a wrong format version, a tensor
            the card lists but the file lacks (or the reverse), a shape or dtype other than the
            card's, or non-finite weights.
    """
    weights_path, card_path = model_paths(path)
    if not weights_path.is_file():
        raise ModelError(f"model weights not found: {weights_path}")
    card = load_card(path)
    try:
        raw = load_file(str(weights_path))
    except Exception as exc:  # safetensors raises its own error types and OSError
        raise ModelError(f"{weights_path}: unreadable weights: {exc}") from exc
    expected = {t["name"]: tuple(t["shape"]) for t in card["tensors"]}
    missing = [k for k in expected if k not in raw]
    if missing:
        raise ModelError(f"{weights_path}: missing tensors {missing} (listed in {card_path})")
    extra = [k for k in raw if k not in expected]
    if extra:
        raise ModelError(f"{weights_path}: tensors {extra} are not in the card {card_path}")
    params: Params = {}
    for name, shape in expected.items():
        arr = raw[name]
        if arr.dtype != np.float32:
            raise ModelError(f"{weights_path}: {name} has dtype {arr.dtype}, expected float32")
        if arr.shape != shape:
            raise ModelError(f"{weights_path}: {name} has shape {arr.shape}, the card says {shape}")
        if not np.all(np.isfinite(arr)):
            raise ModelError(f"{weights_path}: {name} has non-finite values")
        params[name] = arr
    return params, card
