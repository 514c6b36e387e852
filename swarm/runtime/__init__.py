"""Process plumbing shared by every role: pacing, shutdown, status, introspection (no launcher: see :mod:`swarm.launch`)."""
