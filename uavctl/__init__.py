"""uavctl: move UAV base stations so that moving ground users get the highest sum rate."""

__version__ = "0.1.0"
