"""Packages for setuptools: pyproject.toml holds everything else.

Only here because `[tool.setuptools.packages.find]` cannot add the two package-data packages
that are mapped from top-level folders (`package-dir` in pyproject.toml): the shipped scenarios
and policies, which the repository keeps at `scenarios/` and `policies/` and a wheel must carry.
"""

from setuptools import find_packages, setup

setup(
    packages=[
        *find_packages(include=["uavctl", "uavctl.*", "flight_sim", "flight_sim.*"]),
        "uavctl._shipped.scenarios",
        "uavctl._shipped.policies",
    ]
)
