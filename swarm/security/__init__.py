"""The secure profile: mutual TLS and per-identity access control on the bus.

:mod:`swarm.security.acl` says who may do what (pure); :mod:`swarm.security.profile` reads a
profile directory and builds each process's Zenoh TLS settings (no dependency beyond Zenoh's
own); :mod:`swarm.security.pki` makes the CA and the certificates (``cryptography``; only
``swarm secure`` imports it, never a robot process).
"""
