"""Who subscribes to what: read from the router's admin space.

The router (``swarm agent router``) enables a read-only Zenoh admin space. Each process's
liveliness token ``alive/<role>/<id>`` names its Zenoh session; the router lists, per key
expression, the sessions subscribed to it. Joining the two gives every process's subscriptions,
which is how the decentralisation invariant is checked on a live run.
"""

from __future__ import annotations

import json

import zenoh

from swarm.keys import Keys, process_of


def _admin(session: zenoh.Session, selector: str, timeout: float) -> dict[str, set[str]]:
    """Map each key expression under an admin selector to the session ids listed for it."""
    out: dict[str, set[str]] = {}
    for reply in session.get(selector, timeout=timeout):
        if reply.ok is None:
            continue
        key = str(reply.ok.key_expr)
        try:
            data = json.loads(reply.ok.payload.to_bytes())
        except ValueError:
            continue
        zids = {str(z) for kind in ("clients", "peers") for z in data.get(kind, [])}
        out.setdefault(key, set()).update(zids)
    return out


def subscriptions(session: zenoh.Session, keys: Keys, timeout: float = 2.0) -> dict[str, set[str]]:
    """``{"<role>/<id>": {subscribed key expressions}}`` for every live process of the fleet."""
    tokens = _admin(session, f"@/*/router/token/{keys.alive('*', '*')}", timeout)
    subs = _admin(session, "@/*/router/subscriber/**", timeout)
    proc_of_zid: dict[str, str] = {}
    for key, zids in tokens.items():
        proc = process_of(key)
        for z in zids:
            proc_of_zid[z] = proc
    result: dict[str, set[str]] = {proc: set() for proc in proc_of_zid.values()}
    for key, zids in subs.items():
        expr = key.split("/router/subscriber/", 1)[1]
        for z in zids:
            if z in proc_of_zid:
                result[proc_of_zid[z]].add(expr)
    return result
