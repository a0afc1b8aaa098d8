"""An example third-party shape planner: what a lab copies to add its own planner to Pliant.

The only link to Pliant is the entry point below (group ``pliant.shape_planners``); after
``pip install`` (or colcon build) the shape_planner node and the experiment mode find it by
name: ``--set shape_planner.planner=even_arc``.
"""

from __future__ import annotations

from setuptools import find_packages, setup

PACKAGE = "pliant_example_planner"

setup(
    name=PACKAGE,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    package_data={PACKAGE: ["py.typed"]},
    data_files=[
        ("share/ament_index/resource_index/packages", [f"resource/{PACKAGE}"]),
        (f"share/{PACKAGE}", ["package.xml"]),
    ],
    install_requires=["pliant_core"],
    zip_safe=True,
    maintainer="Pliant developers",
    maintainer_email="dev@pliant.invalid",
    description="Example Pliant shape planner: contacts spaced evenly along the desired curve",
    license="Apache-2.0",
    entry_points={"pliant.shape_planners": ["even_arc = pliant_example_planner.even_arc:build"]},
)
