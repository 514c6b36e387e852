"""Who may do what on the bus: process identities and the Zenoh access-control policy (pure).

Every process of a secure run authenticates to the router with a certificate whose common name
is its *identity*. An identity names either one process (``follower/f1``: a robot, an actor, a
bridge) or a role of which a run has one process (``simulator``, ``tracker``, ``learner``), plus
two for people: ``supervisor`` (``swarm up`` and ``swarm train`` watching a run) and
``operator`` (``swarm inspect``, ``swarm stop`` and the other tools). :func:`identity_of` maps a
process's ``(role, id)`` to its identity; :func:`grants` says what an identity may publish and
subscribe, from the key table of DESIGN.md; :func:`access_control` turns a set of identities into
the router's ``access_control`` config with ``default_permission: deny``.

Zenoh checks each message where it crosses the router: *ingress* is what a process sends (a put,
a subscription, a liveliness token), *egress* what the router hands it. A subscription is allowed
by its ingress ``declare_subscriber`` and the samples reach it by an egress ``put`` on the same
keys, so a process only ever receives what it may subscribe to. Every process may learn where the
subscribers are (egress ``declare_subscriber`` on the fleet's keys): a publisher that never hears
of a subscriber sends nothing.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Iterable
from dataclasses import dataclass
from typing import Any

from swarm.keys import Keys
from swarm.messages import ID_PATTERN

PER_PROCESS_ROLES = ("leader", "follower", "actor", "bridge", "sphero-emulator")
"""Roles whose every process has its own certificate, named ``<role>/<id>``."""

ROLE_IDENTITIES = ("router", "simulator", "tracker", "learner", "supervisor", "operator")
"""Identities that stand for a whole role: one certificate serves its process in any run."""

OPERATOR_ROLES = (
    "inspect",
    "stop",
    "chaos",
    "calibrate",
    "bench",
    "fuzz",
    "record",
    "view",
    "recorder",
)
"""Roles of the command-line tools: they authenticate as ``operator``."""


class AclError(ValueError):
    """An identity that the secure profile does not know."""


def identity_of(role: str, ident: str) -> str:
    """The certificate identity of the process ``alive/<role>/<ident>``.

    Raises:
        AclError: a role that has no identity in a secure run (an ``--auto-index`` actor's
            ``claim`` session: under the profile an actor's index is its certificate's).
    """
    if role in PER_PROCESS_ROLES:
        return f"{role}/{ident}"
    if role in ROLE_IDENTITIES:
        return role
    if role in OPERATOR_ROLES:
        return "operator"
    if role == "claim":
        raise AclError(
            "--auto-index cannot be used with --secure: an actor's index is the one in its "
            "certificate (--index N with the certificate actor/actorN)"
        )
    raise AclError(f"role {role!r} has no identity in the secure profile")


def check_identity(identity: str) -> str:
    """``identity`` if it is one the profile can hold; AclError naming it otherwise."""
    role, sep, ident = identity.partition("/")
    if sep:
        if role not in PER_PROCESS_ROLES or not ID_PATTERN.match(ident):
            raise AclError(
                f"identity {identity!r}: a per-process identity is <role>/<id> with role one of "
                f"{', '.join(PER_PROCESS_ROLES)} and an id of letters, digits, '_', '.', '-'"
            )
    elif identity not in ROLE_IDENTITIES:
        raise AclError(
            f"identity {identity!r}: one of {', '.join(ROLE_IDENTITIES)} or <role>/<id> for "
            f"{', '.join(PER_PROCESS_ROLES)}"
        )
    return identity


def file_stem(identity: str) -> str:
    """The file stem of an identity's certificate: ``follower/f1`` -> ``follower.f1``.

    Role names hold no ``.``, so the first ``.`` of a stem always separates role and id.
    """
    return identity.replace("/", ".", 1)


@dataclass(frozen=True)
class Grant:
    """What one identity may do on the bus: key expressions, each a full Zenoh key."""

    put: tuple[str, ...] = ()
    """Keys it may publish on."""
    subscribe: tuple[str, ...] = ()
    """Keys it may subscribe to (and so receive)."""
    tokens: tuple[str, ...] = ()
    """Liveliness tokens it may declare (its own ``alive/<role>/<id>``)."""
    watch: tuple[str, ...] = ()
    """Liveliness tokens it may watch and query (who is alive)."""
    admin: bool = False
    """Whether it may query the router's admin space (``swarm inspect``)."""


def grants(identity: str, keys: Keys) -> Grant:
    """What ``identity`` may do in the fleet of ``keys`` (DESIGN.md's role table, in keys).

    Raises:
        AclError: an identity :func:`check_identity` refuses.
    """
    check_identity(identity)
    role, _, ident = identity.partition("/")
    grant = _role_grants(role, ident, keys)
    # Every process forwards its log lines (swarm.runtime.logs) on its own log key.
    if role == "operator":  # its tools' logs and statuses (a recorder's counts)
        logs = tuple(k for r in OPERATOR_ROLES for k in (keys.log(r), keys.status(r)))
    elif role == "router":
        logs = ()
    else:
        logs = (keys.log(role, ident or "*"),)
    return dataclasses.replace(grant, put=(*grant.put, *logs))


def _role_grants(role: str, ident: str, keys: Keys) -> Grant:
    """:func:`grants` without the log key."""
    train = f"{keys.root}/train/*"
    if role == "router":
        return Grant()
    if role == "simulator":
        return Grant(
            put=(keys.truth(), keys.camera(), keys.status("simulator")),
            subscribe=(keys.cmd(), keys.led(), keys.hw_cmd(), keys.hw_led()),
            tokens=(keys.alive("simulator"),),
        )
    if role == "tracker":
        return Grant(
            put=(keys.pose(), keys.sense(), keys.led(), keys.status("tracker")),
            subscribe=(keys.truth(), keys.camera()),
            tokens=(keys.alive("tracker"),),
        )
    if role == "leader":
        return Grant(
            put=(keys.cmd(ident), keys.status("leader", ident)),
            subscribe=(keys.pose(ident), keys.sense(ident)),
            tokens=(keys.alive("leader", ident),),
        )
    if role == "follower":
        return Grant(
            put=(keys.cmd(ident), keys.status("follower", ident)),
            subscribe=(keys.sense(ident),),
            tokens=(keys.alive("follower", ident),),
        )
    if role == "bridge":
        # One status key per robot it drives (status/bridge/<robot>) and its own.
        return Grant(
            put=(keys.status("bridge"),),
            subscribe=(keys.cmd(), keys.led(), keys.stop()),
            tokens=(keys.alive("bridge", ident),),
        )
    if role == "sphero-emulator":
        return Grant(
            put=(keys.hw_cmd(), keys.hw_led(), keys.status("sphero-emulator", ident)),
            tokens=(keys.alive("sphero-emulator", ident),),
        )
    if role == "learner":
        return Grant(
            put=(f"{train}/params", keys.status("learner")),
            subscribe=(f"{train}/experience/*",),
            tokens=(keys.alive("learner"),),
            watch=(keys.alive("actor"),),
        )
    if role == "actor":
        return Grant(
            put=(f"{train}/experience/{ident}", keys.status("actor", ident)),
            subscribe=(f"{train}/params",),
            tokens=(keys.alive("actor", ident),),
        )
    if role == "supervisor":
        return Grant(
            subscribe=(keys.truth(), keys.pose(), keys.status()),
            tokens=(keys.alive("supervisor"),),
            watch=(keys.alive(),),
        )
    # operator: reads everything, may stop every robot, and declares its tools' tokens.
    return Grant(
        put=(keys.stop(),),
        subscribe=(keys.all(),),
        tokens=tuple(keys.alive(r) for r in OPERATOR_ROLES),
        watch=(keys.alive(),),
        admin=True,
    )


def access_control(identities: Iterable[str], keys: Keys) -> dict[str, Any]:
    """The router's Zenoh ``access_control`` config: each identity allowed its :func:`grants`.

    Everything else is denied (``default_permission: deny``); a certificate whose common name is
    not one of ``identities`` may connect (it is signed by the profile's CA) but do nothing.
    """
    rules: list[dict[str, Any]] = [
        _rule("see-subscribers", ["declare_subscriber"], ["egress"], [keys.all()]),
    ]
    subjects: list[dict[str, Any]] = []
    policies: list[dict[str, Any]] = []
    for identity in sorted(set(identities)):
        g = grants(identity, keys)
        names = ["see-subscribers"]
        admin = ("@/**",) if g.admin else ()
        for suffix, messages, flow, exprs in (
            ("put", ["put"], "ingress", g.put),
            ("subscribe", ["declare_subscriber"], "ingress", g.subscribe),
            ("receive", ["put"], "egress", g.subscribe),
            ("token", ["liveliness_token"], "ingress", g.tokens),
            ("watch", ["declare_liveliness_subscriber", "liveliness_query"], "ingress", g.watch),
            ("alive", ["liveliness_token", "reply"], "egress", g.watch),
            ("admin-query", ["query"], "ingress", admin),
            ("admin-reply", ["reply"], "egress", admin),
        ):
            if exprs:
                rules.append(_rule(f"{identity}:{suffix}", messages, [flow], list(exprs)))
                names.append(f"{identity}:{suffix}")
        subjects.append({"id": identity, "cert_common_names": [identity]})
        policies.append({"id": identity, "rules": names, "subjects": [identity]})
    return {
        "enabled": True,
        "default_permission": "deny",
        "rules": rules,
        "subjects": subjects,
        "policies": policies,
    }


def _rule(rid: str, messages: list[str], flows: list[str], exprs: list[str]) -> dict[str, Any]:
    return {
        "id": rid,
        "permission": "allow",
        "messages": messages,
        "flows": flows,
        "key_exprs": exprs,
    }
