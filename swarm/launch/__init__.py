"""Launchers: the role registry, child argv, process supervision, ``swarm up`` and ``swarm train``.

This is the layer above every role's library code; nothing below it imports it.
"""
