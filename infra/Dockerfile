# Image for any swarm role: `docker compose up` (see compose.yaml, written by `swarm compose`) or
# `docker run swarm:latest swarm agent follower --connect tcp/HOST:7447 --id f1 ...`.
#   docker build -f infra/Dockerfile -t swarm:latest .                      robots, sim, tracker
#   docker build -f infra/Dockerfile --build-arg EXTRAS=[train] -t swarm-train:latest .
#                                                                           + learner and actors
# EXTRAS=[train] adds the train extra (torch, tensorboard): torch's CPU build comes first from
# TORCH_INDEX, without dependencies and pinned by constraints.txt (torch==2.13.0, which the
# CPU build 2.13.0+cpu satisfies), so that the extra's pin finds it installed and pulls no CUDA.
# (Docker is not available on the development machines: no image was built from this file.
# tests/process/test_install.py runs these install steps in a fresh venv.)
FROM python:3.11-slim
ARG EXTRAS=""
ARG TORCH_INDEX=https://download.pytorch.org/whl/cpu
# The sources are built in /tmp/swarm and removed, so that nothing beside the working folder
# shadows the installed package (`python -m agents.ROLE`, which `swarm agent` and `swarm up` run, puts the
# working folder first on sys.path). The wheel carries the trained models (package swarm.models).
# tests/process/test_install.py installs exactly what these COPY lines name.
COPY pyproject.toml constraints.txt README.md /tmp/swarm/
COPY swarm /tmp/swarm/swarm
COPY agents /tmp/swarm/agents
COPY models /tmp/swarm/models
RUN set -e; cd /tmp/swarm; \
    if [ -n "$EXTRAS" ]; then \
      pip install --no-cache-dir --no-deps -c constraints.txt --index-url "$TORCH_INDEX" torch; \
    fi; \
    pip install --no-cache-dir -c constraints.txt ".$EXTRAS"; \
    cd /; rm -rf /tmp/swarm
WORKDIR /opt/swarm
ENV PYTHONUNBUFFERED=1 OMP_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1
CMD ["swarm", "--help"]
