# Image for any swarm role: `docker compose up` (see compose.yaml) or
# `docker run swarm:latest swarm agent follower --connect tcp/HOST:7447 --id f1 ...`.
FROM python:3.11-slim
WORKDIR /opt/swarm
COPY pyproject.toml constraints.txt README.md ./
COPY swarm ./swarm
COPY agents ./agents
RUN pip install --no-cache-dir -c constraints.txt .
ENV PYTHONUNBUFFERED=1 OMP_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1
CMD ["swarm", "--help"]
