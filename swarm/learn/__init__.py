"""Learning the follower policies: the training environment, rewards, Double DQN and Ape-X.

- :mod:`swarm.learn.env`: :class:`~swarm.learn.env.FormationEnv`, a vectorised numpy formation
  environment (Gymnasium vector-env API) with the runtime's geometry, speeds, control period,
  collision rule, velocity loop and sensing errors.
- :mod:`swarm.learn.rewards`: the source paper's rewards and the shaped default, as pure
  functions.

The state encoding shared with the runtime's learned policy lives in
:mod:`swarm.policy.features`. Importing this package starts nothing and needs no torch.
"""
