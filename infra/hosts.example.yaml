# A formation on four hosts, for `swarm hosts infra/hosts.example.yaml [--print] [--out DIR]`.
# The hosts are the network namespaces of `infra/netns.py up 4` (swn0h1..swn0h4 at
# 10.77.0.1..4 when 10.77.0.0/24 is free on this machine; `infra/netns.py list` says).
#
# A real machine is reached over ssh instead (key login, no password prompt), e.g.
#   pi3: {address: 192.0.2.13, ssh: pi@192.0.2.13, swarm: /home/pi/swarm/.venv/bin/swarm}
# and a process on this machine with `local: true` (address: this machine's, as the others
# reach it). `swarm` is the command that runs swarm on that host (default for ssh: swarm on
# its PATH; for local and netns: this Python's bin/swarm).

run: up                 # up: a formation with swarm up's options; train: swarm train's
port: 7447              # the router listens on tcp/<its host's address>:7447

hosts:
  h1: {address: 10.77.0.1, netns: swn0h1}
  h2: {address: 10.77.0.2, netns: swn0h2}
  h3: {address: 10.77.0.3, netns: swn0h3}
  h4: {address: 10.77.0.4, netns: swn0h4}

place:                  # a role on one host, a role split over hosts, or one process by name
  router: h1
  simulator: h2
  tracker: h2
  leader: h3
  follower: [h3, h4]    # f1, f2 on h3; f3 on h4
  # follower/f3: h3     # one process by name wins over its role

options:                # as `swarm up --help` (not listen or out: set from hosts and --out)
  followers: 3
  formation: triangle
  duration: 30
  seed: 1
