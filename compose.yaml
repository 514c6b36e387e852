# One container per role of a simulated run, all joined to the router container.
# Build context is this repository; each service runs `swarm agent ROLE`.
# (Docker is not available on the development machines; this file is for users' hosts.)
x-swarm: &swarm
  build: { context: ., dockerfile: infra/Dockerfile }
  image: swarm:latest
  depends_on: [router]
  restart: "no"

services:
  router:
    <<: *swarm
    depends_on: []
    command: ["swarm", "agent", "router", "--listen", "tcp/0.0.0.0:7447"]
    ports: ["7447:7447"]
  simulator:
    <<: *swarm
    command: ["swarm", "agent", "simulator", "--connect", "tcp/router:7447",
              "--robots", "leader,f1,f2,f3", "--leader-start", "1.75,1.0"]
  tracker:
    <<: *swarm
    command: ["swarm", "agent", "tracker", "--connect", "tcp/router:7447"]
  leader:
    <<: *swarm
    command: ["swarm", "agent", "leader", "--connect", "tcp/router:7447"]
  f1:
    <<: *swarm
    command: ["swarm", "agent", "follower", "--connect", "tcp/router:7447",
              "--id", "f1", "--offset", "-0.15,-0.26"]
  f2:
    <<: *swarm
    command: ["swarm", "agent", "follower", "--connect", "tcp/router:7447",
              "--id", "f2", "--offset", "0.15,-0.26"]
  f3:
    <<: *swarm
    command: ["swarm", "agent", "follower", "--connect", "tcp/router:7447",
              "--id", "f3", "--offset", "0.0,-0.52"]
