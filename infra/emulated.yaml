# swarm up's options for a run through emulated Spheros (docs/hardware.md):
#   swarm chaos --faults kill:follower,kill:bridge,kill:sphero-emulator --config infra/emulated.yaml
robots: emulated
