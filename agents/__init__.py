"""Process entry points: one module per role, each with a typed ``main``.

Each ``main`` installs the stop flag, opens its :class:`~swarm.bus.Bus` in a ``with`` block,
wires library objects to keys and returns an exit status. Argument parsing lives in
:mod:`swarm.cli` (``swarm agent ROLE ...``).
"""
