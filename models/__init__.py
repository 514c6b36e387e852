"""The trained models, shipped as the package ``swarm.models`` (see ``README.md``)."""
