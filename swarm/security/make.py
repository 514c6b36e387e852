"""Make, extend, renew, revoke and export secure profiles (``swarm secure ...``).

See :mod:`swarm.security.profile` for the directory layout. ``init`` makes the CA and every
identity's certificate; ``issue`` adds identities or renews their certificates under the same CA
(a process picks its new certificate up when it restarts; the router re-reads the ACL when it
restarts); ``export`` copies what one host needs, without the CA's key.
"""

from __future__ import annotations

import json
import shutil
from collections.abc import Iterable
from pathlib import Path

from cryptography import x509
from cryptography.hazmat.primitives.asymmetric import ec

from swarm.keys import Keys
from swarm.security import pki
from swarm.security.acl import check_identity
from swarm.security.profile import PROFILE_FILE, Profile, ProfileError, settings_json

CA_DAYS = 3650
"""Validity of a profile's CA [days]."""


def default_identities(
    followers: int = 3,
    leader: str = "leader",
    robots: tuple[str, ...] = (),
    actors: int = 2,
    bridges: tuple[str, ...] = ("bridge",),
    emulators: tuple[str, ...] = ("emulator",),
) -> list[str]:
    """Every identity of a run: the roles, the leader, each follower, actor, bridge and emulator.

    ``robots`` (follower ids) replaces the default ids ``f1..f<followers>``.
    """
    ids = list(robots) or [f"f{i}" for i in range(1, followers + 1)]
    return [
        "router",
        "simulator",
        "tracker",
        "learner",
        "supervisor",
        "operator",
        f"leader/{leader}",
        *(f"follower/{i}" for i in ids),
        *(f"actor/actor{i}" for i in range(actors)),
        *(f"bridge/{b}" for b in bridges),
        *(f"sphero-emulator/{e}" for e in emulators),
    ]


def init(
    root: Path,
    identities: Iterable[str],
    fleet: str = "default",
    hosts: Iterable[str] = (),
    days: int = 365,
    force: bool = False,
) -> Profile:
    """Make a new profile in ``root``: a CA, one certificate per identity, the Zenoh configs.

    Raises:
        ProfileError: ``root`` already holds a profile (and not ``force``), a bad identity,
            host or number of days.
    """
    root = Path(root).resolve()
    if (root / PROFILE_FILE).exists() and not force:
        raise ProfileError(f"{root} already holds a profile: give --force to replace it")
    Keys(fleet)  # a bad fleet name is a ValueError naming it
    ids = _identities(identities)
    if "router" not in ids:
        ids.insert(0, "router")
    profile = Profile(root, fleet, tuple(ids), _hosts(hosts))
    _check_days(days)
    for sub in ("certs", "zenoh"):
        (root / sub).mkdir(parents=True, exist_ok=True)
    ca, ca_key = pki.make_ca(f"swarm {fleet} CA", CA_DAYS)
    pki.write_cert(profile.ca, ca)
    pki.write_key(profile.ca_key, ca_key)
    for identity in ids:
        _issue_one(profile, ca, ca_key, identity, days)
    _write_manifest(profile)
    return profile


def issue(
    root: Path, identities: Iterable[str], days: int = 365, hosts: Iterable[str] = ()
) -> Profile:
    """Add ``identities`` to the profile in ``root``, or renew their certificates (same CA).

    ``hosts`` adds names of the router's host (and renews the router's certificate). The
    router's config (its ACL) is rewritten to include every identity; the CA's key must be in
    ``root``.
    """
    profile = Profile.load(root)
    if not profile.ca_key.is_file():
        raise ProfileError(f"{profile.ca_key}: the CA's key is needed to issue certificates")
    _check_days(days)
    ca, ca_key = pki.read_cert(profile.ca), pki.read_key(profile.ca_key)
    new = _identities(identities)
    more = _hosts(hosts)
    if more and "router" not in new:
        new.append("router")
    profile = Profile(
        profile.root,
        profile.fleet,
        tuple(dict.fromkeys([*profile.identities, *new])),
        tuple(dict.fromkeys([*profile.hosts, *more])),
    )
    for identity in new:
        _issue_one(profile, ca, ca_key, identity, days)
    _write_router_config(profile)
    _write_manifest(profile)
    return profile


def revoke(root: Path, identities: Iterable[str]) -> Profile:
    """Take ``identities`` out of the profile: their files are deleted and the router's ACL no
    longer names them, so once the router restarts their certificates (still signed by the CA:
    Zenoh checks no revocation list) connect to a router that lets them do nothing."""
    profile = Profile.load(root)
    gone = _identities(identities)
    profile.require(gone)
    if "router" in gone:
        raise ProfileError("revoke: the router's identity cannot be revoked (make a new profile)")
    for identity in gone:
        for path in (profile.cert(identity), profile.key(identity), profile.zenoh_file(identity)):
            path.unlink(missing_ok=True)
    profile = Profile(
        profile.root,
        profile.fleet,
        tuple(i for i in profile.identities if i not in gone),
        profile.hosts,
    )
    _write_router_config(profile)
    _write_manifest(profile)
    return profile


def export(root: Path, identities: Iterable[str], out: Path) -> Profile:
    """Copy into ``out`` what a host running ``identities`` needs (never the CA's key)."""
    profile = Profile.load(root)
    wanted = _identities(identities)
    profile.require(wanted)
    out = Path(out).resolve()
    if out == profile.root:
        raise ProfileError("export: the output directory must not be the profile itself")
    (out / "certs").mkdir(parents=True, exist_ok=True)
    (out / "zenoh").mkdir(parents=True, exist_ok=True)
    shutil.copyfile(profile.ca, out / "ca.crt")
    part = Profile(out, profile.fleet, tuple(wanted), profile.hosts)
    for identity in wanted:
        cert, key, _ = profile.files_of(identity)
        shutil.copyfile(cert, part.cert(identity))
        shutil.copyfile(key, part.key(identity))
        part.key(identity).chmod(0o600)
        _write_zenoh_config(part, identity)
    _write_manifest(part)
    return part


def show(root: Path) -> list[tuple[str, pki.CertInfo]]:
    """``(identity, certificate info)`` of the CA (identity ``ca``) and every identity."""
    profile = Profile.load(root)
    rows = [("ca", pki.info(pki.read_cert(profile.ca)))]
    for identity in profile.identities:
        rows.append((identity, pki.info(pki.read_cert(profile.cert(identity)))))
    return rows


def _identities(identities: Iterable[str]) -> list[str]:
    """Checked identities, each once, in order (their file stems are distinct: role names
    hold no ``.``)."""
    return list(dict.fromkeys(check_identity(i) for i in identities))


def _hosts(hosts: Iterable[str]) -> tuple[str, ...]:
    try:
        return tuple(dict.fromkeys(pki.check_host(h) for h in hosts))
    except pki.PkiError as exc:
        raise ProfileError(str(exc)) from None


def _check_days(days: int) -> None:
    if not 1 <= days <= CA_DAYS:
        raise ProfileError(f"--days must be in 1..{CA_DAYS}, got {days}")


def _issue_one(
    profile: Profile,
    ca: x509.Certificate,
    ca_key: ec.EllipticCurvePrivateKey,
    identity: str,
    days: int,
) -> None:
    hosts = (*pki.LOCAL_HOSTS, *profile.hosts) if identity == "router" else ()
    cert, key = pki.issue(ca, ca_key, identity, days, hosts)
    pki.write_cert(profile.cert(identity), cert)
    pki.write_key(profile.key(identity), key)
    _write_zenoh_config(profile, identity)


def _write_zenoh_config(profile: Profile, identity: str) -> None:
    doc = settings_json(profile.settings(identity, router=identity == "router"))
    doc["mode"] = "router" if identity == "router" else "client"
    doc.setdefault("scouting", {})["multicast"] = {"enabled": False}
    path = profile.zenoh_file(identity)
    path.write_text(json.dumps(doc, indent=2, sort_keys=True) + "\n")
    path.chmod(0o600)


def _write_router_config(profile: Profile) -> None:
    if "router" in profile.identities:
        _write_zenoh_config(profile, "router")


def _write_manifest(profile: Profile) -> None:
    path = profile.root / PROFILE_FILE
    path.write_text(json.dumps(profile.manifest(), indent=2) + "\n")
