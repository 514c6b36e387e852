"""The learner's check of its actors: experience is only taken from actors that train the same
thing.

Every experience batch carries its actor's *terms* (:func:`actor_terms`: the parts of the
training config the transitions depend on, the robot spec and the observation width, as JSON)
and a random *instance* id of the actor process. The learner's :class:`ActorGate` compares each
actor's terms with its own and refuses a mismatched actor, or a second process under an id
another live process already uses, with a one-line reason; the refusals travel back to the
actors in the parameter messages (:attr:`swarm.messages.Params.refused`), so the refused actor
stops with the same reason and training goes on. Pure logic: no network, no clock of its own.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
from dataclasses import dataclass, field
from typing import Any

from swarm.learn.config import TrainConfig
from swarm.robot import RobotSpec

TERMS_FIELDS = (
    "model",
    "state",
    "encoding",
    "reward",
    "collision_penalty",
    "shield",
    "n_step",
    "gamma",
    "max_steps",
    "velocity_lag",
)
"""The :class:`TrainConfig` fields that the transitions an actor sends depend on."""

SILENCE_S = 5.0
"""An actor id whose process has sent nothing for this long may be taken by a new process (a
restart) [s]."""


MAX_GONE = 1024
"""Released actor instances remembered (their late batches are taken without a claim)."""


def actor_terms(cfg: TrainConfig, robot: RobotSpec, obs_size: int) -> dict[str, Any]:
    """What an actor's experience depends on: :data:`TERMS_FIELDS` of ``cfg`` (with its preset
    applied), the robot spec and the observation width."""
    values = {name: getattr(cfg, name) for name in TERMS_FIELDS}
    return {**values, "robot": dataclasses.asdict(robot), "obs_size": int(obs_size)}


def terms_text(terms: dict[str, Any]) -> str:
    """Canonical JSON of ``terms`` (sorted keys, no spaces)."""
    return json.dumps(terms, sort_keys=True, separators=(",", ":"))


def digest(terms: dict[str, Any]) -> str:
    """A short digest of ``terms`` (16 hex digits of SHA-256 of :func:`terms_text`)."""
    return hashlib.sha256(terms_text(terms).encode()).hexdigest()[:16]


def first_difference(mine: dict[str, Any], theirs: Any) -> str | None:
    """``--x THEIRS, the learner's MINE`` for the first differing term, or None if they agree."""
    if not isinstance(theirs, dict):
        return "its terms are not a JSON object"
    for key in sorted(set(mine) | set(theirs)):
        a, b = mine.get(key), theirs.get(key)
        if isinstance(a, dict) and isinstance(b, dict):
            for sub in sorted(set(a) | set(b)):
                if a.get(sub) != b.get(sub):
                    return (
                        f"--{key}-{sub.replace('_', '-')} {b.get(sub)}, the learner's {a.get(sub)}"
                    )
        elif a != b:
            name = "observation width" if key == "obs_size" else f"--{key.replace('_', '-')}"
            return f"{name} {b}, the learner's {a}"
    return None


@dataclass
class _Seen:
    instance: str
    last: float


@dataclass
class ActorGate:
    """Which actor processes a learner takes experience from.

    Args:
        terms: the learner's own terms (:func:`actor_terms`).
        silence_s: after this long without a batch, an actor's id is free for a new process;
            :meth:`release` frees it at once when its process is known to be gone.
    """

    terms: dict[str, Any]
    silence_s: float = SILENCE_S
    refused: dict[str, str] = field(default_factory=dict)
    """Refused instances and their one-line reasons, newest last."""
    refused_batches: int = 0
    """Batches dropped because their actor was refused."""
    _by_id: dict[str, _Seen] = field(default_factory=dict)
    _gone: dict[str, None] = field(default_factory=dict)  # released instances, oldest first

    def admit(self, actor: str, instance: str, terms: str, obs_size: int, now: float) -> bool:
        """Whether to take a batch of ``actor`` (process ``instance``) that arrived at ``now`` [s].

        Refused: an instance refused before; terms that are not the learner's (the reason names
        the first differing option and both values); a batch whose observation width is not the
        learner's; a second live process under an id that another instance has used within
        ``silence_s``.
        """
        if instance in self._gone:
            return True  # a batch sent before its process died: good experience, no claim
        reason = self.refused.get(instance)
        if reason is None:
            reason = self._check(actor, instance, terms, obs_size, now)
        if reason is not None:
            self.refused.setdefault(instance, reason)
            self.refused_batches += 1
            return False
        self._by_id[actor] = _Seen(instance, now)
        return True

    def _check(
        self, actor: str, instance: str, terms: str, obs_size: int, now: float
    ) -> str | None:
        try:
            theirs = json.loads(terms)
        except json.JSONDecodeError:
            return f"{actor}: its terms are not JSON"
        diff = first_difference(self.terms, theirs)
        if diff is not None:
            return f"{actor}: {diff}"
        if obs_size != self.terms["obs_size"]:
            return f"{actor}: observation width {obs_size}, the learner's {self.terms['obs_size']}"
        seen = self._by_id.get(actor)
        if seen is not None and seen.instance != instance and now - seen.last < self.silence_s:
            return f"{actor}: another process already runs as {actor}"
        return None

    def release(self, actor: str) -> None:
        """The process that ran as ``actor`` is gone (its liveliness token was dropped): the id
        is free for a new process at once, without waiting ``silence_s`` (a restart)."""
        seen = self._by_id.pop(actor, None)
        if seen is not None:
            self._gone[seen.instance] = None
            while len(self._gone) > MAX_GONE:
                del self._gone[next(iter(self._gone))]

    def refusals(self, limit: int) -> tuple[str, ...]:
        """The newest ``limit`` refusals as ``'<instance> <reason>'`` (for the params message)."""
        items = list(self.refused.items())[-limit:]
        return tuple(f"{instance} {reason}" for instance, reason in items)


def refusal_for(instance: str, refused: tuple[str, ...]) -> str | None:
    """The learner's reason for refusing ``instance``, from a params message, or None."""
    prefix = instance + " "
    for item in refused:
        if item.startswith(prefix):
            return item[len(prefix) :]
    return None
