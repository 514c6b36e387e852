"""A secure profile directory, and the Zenoh settings it gives each process.

Layout (``swarm secure init DIR`` writes it; :mod:`swarm.security.make`)::

    DIR/profile.json          fleet, identities, router host names (no secrets)
    DIR/ca.crt                the CA certificate every process trusts
    DIR/ca.key                the CA's private key: only `swarm secure` needs it; keep it offline
    DIR/certs/<stem>.crt      one certificate per identity (stem: follower/f1 -> follower.f1)
    DIR/certs/<stem>.key      its private key (0600)
    DIR/zenoh/<stem>.json5    that identity's Zenoh config: TLS with its certificate; the
                              router's also listens with mutual TLS and holds the ACL

A process started with ``--secure DIR`` loads ``DIR/zenoh/<its identity>.json5`` as its Zenoh
config, with the certificate paths resolved under DIR as it is now (the directory may move or be
copied to another host), and its mode and endpoints from the usual options. A host needs only
``profile.json``, ``ca.crt`` and its own identities' files (``swarm secure export``).
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from swarm.keys import Keys
from swarm.security.acl import AclError, access_control, check_identity, file_stem

PROFILE_FILE = "profile.json"
PROFILE_VERSION = 1
TLS = "transport/link/tls"


class ProfileError(ValueError):
    """A profile directory that is missing, incomplete or for another fleet; names the file."""


@dataclass(frozen=True)
class Profile:
    """A secure profile directory as read from its ``profile.json``."""

    root: Path
    fleet: str
    identities: tuple[str, ...]
    hosts: tuple[str, ...]
    """Names of the router's host in its certificate (besides localhost)."""

    @property
    def keys(self) -> Keys:
        return Keys(self.fleet)

    @property
    def ca(self) -> Path:
        """The CA certificate."""
        return self.root / "ca.crt"

    @property
    def ca_key(self) -> Path:
        return self.root / "ca.key"

    def cert(self, identity: str) -> Path:
        return self.root / "certs" / f"{file_stem(identity)}.crt"

    def key(self, identity: str) -> Path:
        return self.root / "certs" / f"{file_stem(identity)}.key"

    def zenoh_file(self, identity: str) -> Path:
        return self.root / "zenoh" / f"{file_stem(identity)}.json5"

    @classmethod
    def load(cls, root: str | Path, fleet: str | None = None) -> Profile:
        """Read ``root/profile.json``; with ``fleet``, the profile must be that fleet's.

        Raises:
            ProfileError: no such directory or file, a malformed one, or one of another fleet
                (one line naming it).
        """
        root = Path(root).resolve()
        path = root / PROFILE_FILE
        if not path.is_file():
            raise ProfileError(
                f"--secure {root}: no {PROFILE_FILE} (make a profile with swarm secure init DIR)"
            )
        try:
            data = json.loads(path.read_text())
            if data.get("version") != PROFILE_VERSION:
                raise ProfileError(f"{path}: version must be {PROFILE_VERSION}")
            profile = cls(
                root=root,
                fleet=str(data["fleet"]),
                identities=tuple(check_identity(str(i)) for i in data["identities"]),
                hosts=tuple(str(h) for h in data.get("hosts", ())),
            )
            Keys(profile.fleet)  # validates the fleet name
        except (ValueError, KeyError, TypeError, AttributeError) as exc:
            if isinstance(exc, ProfileError):
                raise
            raise ProfileError(f"{path}: malformed ({exc})") from None
        if fleet is not None and profile.fleet != fleet:
            raise ProfileError(f"--secure {root} is for fleet {profile.fleet!r}, not {fleet!r}")
        return profile

    def manifest(self) -> dict[str, Any]:
        """The content of ``profile.json``."""
        return {
            "version": PROFILE_VERSION,
            "fleet": self.fleet,
            "identities": sorted(self.identities),
            "hosts": list(self.hosts),
        }

    def require(self, identities: list[str] | tuple[str, ...]) -> None:
        """Raise ProfileError naming every identity of ``identities`` the profile lacks."""
        missing = [i for i in identities if i not in self.identities]
        if missing:
            raise ProfileError(
                f"--secure {self.root}: no certificate for {', '.join(missing)} (add it with "
                f"swarm secure issue {self.root} {' '.join(missing)})"
            )

    def settings(self, identity: str, router: bool) -> dict[str, Any]:
        """The Zenoh options of ``identity``'s config (``path -> value``), with paths under root.

        A client connects with its certificate and checks the router's host name; the router
        listens with mutual TLS (a client must show a certificate of the CA) and enforces
        :func:`~swarm.security.acl.access_control`. Only TLS links are opened or accepted, and a
        link closes when a certificate on it expires.
        """
        out: dict[str, Any] = {
            "transport/link/protocols": ["tls"],
            f"{TLS}/root_ca_certificate": str(self.ca),
            f"{TLS}/enable_mtls": True,
            f"{TLS}/close_link_on_expiration": True,
        }
        if router:
            out[f"{TLS}/listen_private_key"] = str(self.key(identity))
            out[f"{TLS}/listen_certificate"] = str(self.cert(identity))
            out["access_control"] = access_control(self.identities, self.keys)
        else:
            out[f"{TLS}/connect_private_key"] = str(self.key(identity))
            out[f"{TLS}/connect_certificate"] = str(self.cert(identity))
            out[f"{TLS}/verify_name_on_connect"] = True
        return out

    def files_of(self, identity: str) -> tuple[Path, Path, Path]:
        """``(certificate, key, zenoh config)`` of ``identity``, checked to exist.

        Raises:
            ProfileError: the identity is not in the profile, or one of its files is missing.
        """
        try:
            check_identity(identity)
        except AclError as exc:
            raise ProfileError(str(exc)) from None
        self.require([identity])
        files = (self.cert(identity), self.key(identity), self.zenoh_file(identity))
        for f in (self.ca, *files):
            if not f.is_file():
                raise ProfileError(f"--secure {self.root}: {identity} needs {f}, which is missing")
        return files


def settings_json(settings: dict[str, Any]) -> dict[str, Any]:
    """Nest ``path -> value`` settings into a Zenoh config document."""
    doc: dict[str, Any] = {}
    for path, value in settings.items():
        node = doc
        *parents, leaf = path.split("/")
        for part in parents:
            node = node.setdefault(part, {})
        node[leaf] = value
    return doc
