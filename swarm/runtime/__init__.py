"""Process plumbing shared by every role: pacing, shutdown, status, introspection.

No launcher lives here (see :mod:`swarm.launch`), so every role's library may import it.
"""
