"""Package data: the repository's top-level `scenarios/` and `policies/`, mapped here by
pyproject.toml when a wheel is built (see `uavctl.resources`). Nothing is copied in git."""
