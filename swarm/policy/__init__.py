"""Follower policies: the interface, the shared observation and its featurisation, and policies.

- :mod:`swarm.policy.base`: :class:`~swarm.policy.base.Observation` (what a follower knows at one
  control tick), :func:`~swarm.policy.base.paper_features` /
  :func:`~swarm.policy.base.extended_features` (the fixed-size network inputs) and the
  :class:`~swarm.policy.base.Policy` protocol (observation in, action index 0..7 out).
- :mod:`swarm.policy.baseline`: the classical controller every learned policy is judged against.

Policies are plain objects with numpy only (a robot process must not need torch); importing this
package starts nothing.
"""
