# Image for any swarm role: `docker compose up` (see compose.yaml) or
# `docker run swarm:latest swarm agent follower --connect tcp/HOST:7447 --id f1 ...`.
FROM python:3.11-slim
# The sources are built in /tmp/swarm and removed, so that nothing beside the working folder
# shadows the installed package (`python -m agents.ROLE`, which `swarm agent` and `swarm up` run, puts the
# working folder first on sys.path). The wheel carries the trained models (package swarm.models).
# tests/process/test_install.py installs exactly what these COPY lines name.
COPY pyproject.toml constraints.txt README.md /tmp/swarm/
COPY swarm /tmp/swarm/swarm
COPY agents /tmp/swarm/agents
COPY models /tmp/swarm/models
RUN pip install --no-cache-dir -c /tmp/swarm/constraints.txt /tmp/swarm && rm -rf /tmp/swarm
WORKDIR /opt/swarm
ENV PYTHONUNBUFFERED=1 OMP_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1
CMD ["swarm", "--help"]
