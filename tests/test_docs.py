"""The README and docs/ say what is there: every repository path they name exists, every
Python name they give (``swarm.learn.kernels.tree_set``) resolves, and every ``swarm`` command
line they show uses options (and option values) that the CLI accepts."""

from __future__ import annotations

import argparse
import importlib
import re
from pathlib import Path

import pytest

from swarm.cli import build_parser, calibrate_bridge_parser

REPO = Path(__file__).resolve().parents[1]
DOCS = [REPO / "README.md", *sorted((REPO / "docs").glob("*.md"))]

_PATH = re.compile(
    r"(?<![\w/.-])((?:swarm|agents|infra|tests|models|docs|\.ci)/[\w./-]*[\w/]"
    r"|compose\.yaml|pyproject\.toml|constraints\.txt)"
)
_ZENOH_KEY = re.compile(r"^swarm/default/")  # the bus's keys (docs/runtime.md), not files
_GYM_ID = re.compile(r"^swarm/\w+-v\d+$")  # a Gymnasium id, such as swarm/FormationReach-v0
_COMMAND = re.compile(r"(?:^|[\s`(/])swarm ([a-z][\w-]*(?: [^`\n|;&#]*)?)")
_WORD = re.compile(r"^[a-z][a-z0-9-]*$")


def _texts() -> list[tuple[str, str]]:
    """Each doc's name and text, shell continuations (backslash-newline) joined."""
    return [(p.name, re.sub(r"\\\n\s*", " ", p.read_text())) for p in DOCS]


def _missing_paths(name: str, text: str) -> list[str]:
    """The repository paths that ``text`` names and the tree lacks (``runs/`` is output)."""
    missing = []
    for m in _PATH.finditer(text):
        path = m.group(1).rstrip(".").split("::")[0]
        if "..." in path or "*" in path or _ZENOH_KEY.match(path) or _GYM_ID.match(path):
            continue
        # A model is named by its stem: models/reach is models/reach.safetensors and .json.
        if not (REPO / path).exists() and not (REPO / f"{path}.safetensors").exists():
            missing.append(f"{name}: {path}")
    return missing


def test_every_repository_path_in_the_docs_exists() -> None:
    missing = [m for name, text in _texts() for m in _missing_paths(name, text)]
    assert missing == []


def test_the_path_check_finds_a_missing_path() -> None:
    text = "see `swarm/learn/replay.py`, `models/reach`, `swarm/default/cmd/f1` and `infra/gone.sh`"
    assert _missing_paths("x.md", text) == ["x.md: infra/gone.sh"]


_DOTTED = re.compile(r"`((?:swarm|agents)\.[\w.]*\w)(?:\([^`]*\))?`")


def _unresolved(name: str, text: str) -> list[str]:
    """The dotted Python names in backticks in ``text`` that import and attribute lookup do
    not find (the longest importable module, then attributes)."""
    unresolved = []
    for dotted in sorted({m.group(1) for m in _DOTTED.finditer(text)}):
        parts = dotted.split(".")
        for i in range(len(parts), 0, -1):
            try:
                obj: object = importlib.import_module(".".join(parts[:i]))
            except ImportError:
                continue
            rest = parts[i:]
            break
        else:  # pragma: no cover - "swarm" itself always imports
            unresolved.append(f"{name}: {dotted}")
            continue
        for attr in rest:
            if not hasattr(obj, attr):
                unresolved.append(f"{name}: {dotted}")
                break
            obj = getattr(obj, attr)
    return unresolved


def test_every_python_name_in_the_docs_resolves() -> None:
    unresolved = [u for name, text in _texts() for u in _unresolved(name, text)]
    assert unresolved == []


def test_the_name_check_finds_a_missing_name() -> None:
    text = "`swarm.learn.kernels.tree_set`, `swarm.learn.replay.NoSuchThing` and `swarm.nomodule.x`"
    assert _unresolved("x.md", text) == [
        "x.md: swarm.learn.replay.NoSuchThing",
        "x.md: swarm.nomodule.x",
    ]


def _subcommands(parser: argparse.ArgumentParser) -> dict[str, argparse.ArgumentParser]:
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            return dict(action.choices)
    return {}


def _command_errors(name: str, text: str, root: argparse.ArgumentParser) -> list[str]:
    """The options (and values of options with choices) in ``text``'s ``swarm ...`` lines that
    the parser of their command does not accept. A line whose command cannot be resolved (a
    placeholder such as ROLE, or a process's error message) is passed over."""
    errors = []
    for m in _COMMAND.finditer(text):
        words = m.group(1).split()
        if words[:2] == ["calibrate", "bridge"]:
            parser, path, rest = calibrate_bridge_parser(), words[:2], words[2:]
        else:
            parser, path, rest = root, [], words
            while rest and (subs := _subcommands(parser)) and rest[0] in subs:
                parser, path, rest = subs[rest[0]], [*path, rest[0]], rest[1:]
            if not path or (_subcommands(parser) and rest and not rest[0].startswith("-")):
                continue
        actions = {o: a for a in parser._actions for o in a.option_strings}
        for i, word in enumerate(rest):
            flag = word.split("=")[0].rstrip(".,:)'\"")
            if not re.fullmatch(r"--[a-z][\w-]*", flag):
                continue
            where = f"{name}: swarm {' '.join(path)} {flag}"
            if flag not in actions:
                errors.append(where)
                continue
            choices = actions[flag].choices
            value = (
                word.split("=", 1)[1] if "=" in word else (rest[i + 1] if i + 1 < len(rest) else "")
            )
            if choices and _WORD.match(value) and value not in choices:
                errors.append(f"{where} {value}")
    return errors


@pytest.fixture(scope="module")
def root() -> argparse.ArgumentParser:
    return build_parser()


def test_every_swarm_command_in_the_docs_takes_its_options(root: argparse.ArgumentParser) -> None:
    errors = [e for name, text in _texts() for e in _command_errors(name, text, root)]
    assert errors == []


def test_the_command_check_finds_a_wrong_option(root: argparse.ArgumentParser) -> None:
    text = (
        "`swarm up --followers 3 --no-such-flag 1` and\n"
        "swarm calibrate bridge --inventory a.yaml --robot f1 --speed 3 --method sonar\n"
        "swarm agent ROLE --whatever\n"
        "swarm agent learner: refused actor1: --encoding polar\n"
    )
    assert _command_errors("x.md", text, root) == [
        "x.md: swarm up --no-such-flag",
        "x.md: swarm calibrate bridge --speed",
        "x.md: swarm calibrate bridge --method sonar",
    ]
