# Like infra/emulated.yaml, with the bridge's command timeout and the robots' own motion timeout
# at 0.2 s instead of 0.5 s (docs/benchmarks.md, "The Sphero bridge"):
#   swarm chaos --faults kill:follower,kill:bridge --config infra/emulated-fast-stop.yaml
robots: emulated
bridge:
  cmd_timeout: 0.2
  motion_timeout: 0.2
