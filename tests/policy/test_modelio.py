"""Model files: save/load round trip, the card's added fields, and every error."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from safetensors.numpy import save_file

from swarm.learn.numpy_mlp import init_params, param_names
from swarm.policy.modelio import (
    FORMAT_VERSION,
    ModelError,
    load_card,
    load_model,
    model_paths,
    save_model,
)

CARD = {"name": "reach", "state": "paper", "encoding": "polar", "train": {"lr": 3e-4}, "steps": 7}


def saved(tmp_path: Path) -> tuple[Path, dict[str, np.ndarray]]:
    params = init_params(8, (64, 64), 8, seed=0)
    save_model(tmp_path / "reach", params, CARD)
    return tmp_path / "reach", params


def test_round_trip(tmp_path: Path) -> None:
    params = init_params(8, (64, 64), 8, seed=0)
    weights, card_path = save_model(tmp_path / "models" / "reach.safetensors", params, CARD)
    assert weights == tmp_path / "models" / "reach.safetensors"
    assert card_path == tmp_path / "models" / "reach.json"
    for name in ("reach", "reach.safetensors", "reach.json"):
        loaded, card = load_model(tmp_path / "models" / name)
        assert list(loaded) == param_names(3)
        assert all(np.array_equal(loaded[k], params[k]) for k in params)
        assert all(v.dtype == np.float32 for v in loaded.values())
    assert {k: card[k] for k in CARD} == CARD
    assert card["format_version"] == FORMAT_VERSION
    assert card["tensors"][0] == {"name": "fc0.weight", "shape": [64, 8], "dtype": "float32"}
    assert [t["name"] for t in card["tensors"]] == param_names(3)
    assert "fc{i}.weight" in card["layout"]
    assert "format" not in CARD  # the given card is not modified
    assert sorted(p.name for p in (tmp_path / "models").iterdir()) == [
        "reach.json",
        "reach.safetensors",
    ]


def test_float64_params_are_stored_as_float32(tmp_path: Path) -> None:
    params = {k: v.astype(np.float64) for k, v in init_params(2, (3,), 2).items()}
    save_model(tmp_path / "m", params, {})
    loaded, _ = load_model(tmp_path / "m")
    assert all(v.dtype == np.float32 for v in loaded.values())


def test_model_paths_keep_dots_in_names() -> None:
    assert model_paths("a/reach.v2") == (Path("a/reach.v2.safetensors"), Path("a/reach.v2.json"))


def test_missing_files(tmp_path: Path) -> None:
    with pytest.raises(ModelError, match="weights not found"):
        load_model(tmp_path / "nothing")
    path, _ = saved(tmp_path)
    (tmp_path / "reach.json").unlink()
    with pytest.raises(ModelError, match="card not found"):
        load_model(path)
    assert issubclass(ModelError, ValueError)


def rewrite_card(tmp_path: Path, change: dict[str, object]) -> None:
    p = tmp_path / "reach.json"
    card = json.loads(p.read_text())
    card.update(change)
    p.write_text(json.dumps(card))


def test_missing_and_extra_tensors(tmp_path: Path) -> None:
    path, _ = saved(tmp_path)
    card = json.loads((tmp_path / "reach.json").read_text())
    rewrite_card(tmp_path, {"tensors": [*card["tensors"], {"name": "fc3.weight", "shape": [1]}]})
    with pytest.raises(ModelError, match=r"missing tensors \['fc3.weight'\]"):
        load_model(path)
    rewrite_card(tmp_path, {"tensors": card["tensors"][:-1]})
    with pytest.raises(ModelError, match="not in the card"):
        load_model(path)


def test_shape_mismatch(tmp_path: Path) -> None:
    path, _ = saved(tmp_path)
    card = json.loads((tmp_path / "reach.json").read_text())
    card["tensors"][2]["shape"] = [64, 63]
    rewrite_card(tmp_path, {"tensors": card["tensors"]})
    with pytest.raises(ModelError, match=r"fc1\.weight has shape \(64, 64\), the card says"):
        load_model(path)


def test_non_finite_weights(tmp_path: Path) -> None:
    path, params = saved(tmp_path)
    bad = dict(params)
    bad["fc1.bias"] = bad["fc1.bias"].copy()
    bad["fc1.bias"][3] = np.nan
    with pytest.raises(ModelError, match="non-finite"):
        save_model(tmp_path / "other", bad, CARD)
    save_file(bad, str(tmp_path / "reach.safetensors"))  # written behind save_model's back
    with pytest.raises(ModelError, match=r"fc1\.bias has non-finite"):
        load_model(path)


def test_wrong_dtype(tmp_path: Path) -> None:
    path, params = saved(tmp_path)
    save_file({k: v.astype(np.float16) for k, v in params.items()}, str(path) + ".safetensors")
    with pytest.raises(ModelError, match="dtype float16"):
        load_model(path)


def test_corrupt_files(tmp_path: Path) -> None:
    path, _ = saved(tmp_path)
    (tmp_path / "reach.json").write_text("{not json")
    with pytest.raises(ModelError, match="unreadable model card"):
        load_model(path)
    (tmp_path / "reach.json").write_text("[1, 2]")
    with pytest.raises(ModelError, match="JSON object"):
        load_card(path)
    saved(tmp_path)
    (tmp_path / "reach.safetensors").write_bytes(b"\x00\x01garbage")
    with pytest.raises(ModelError, match="unreadable weights"):
        load_model(path)


def test_wrong_format_version(tmp_path: Path) -> None:
    path, _ = saved(tmp_path)
    rewrite_card(tmp_path, {"format_version": FORMAT_VERSION + 1})
    with pytest.raises(ModelError, match="version"):
        load_model(path)
    rewrite_card(tmp_path, {"format_version": FORMAT_VERSION, "tensors": "all of them"})
    with pytest.raises(ModelError, match="'tensors'"):
        load_model(path)


def test_save_rejects_empty_params_and_unserialisable_cards(tmp_path: Path) -> None:
    with pytest.raises(ModelError, match="no parameters"):
        save_model(tmp_path / "m", {}, {})
    params = init_params(2, (3,), 2)
    with pytest.raises(ModelError, match="JSON"):
        save_model(tmp_path / "m", params, {"when": object()})
    with pytest.raises(ModelError, match="JSON"):
        save_model(tmp_path / "m", params, {"score": float("nan")})
    assert not list(tmp_path.iterdir())  # nothing half-written
