"""swarm: decentralized leader-follower formation control over Eclipse Zenoh.

Importing this package starts nothing: no session, no thread, no global state.
"""

__version__ = "0.1.0"
