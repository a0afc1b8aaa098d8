from __future__ import annotations

from setuptools import find_packages, setup

PACKAGE = "pliant_viz"

setup(
    name=PACKAGE,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    package_data={PACKAGE: ["py.typed"]},
    data_files=[
        ("share/ament_index/resource_index/packages", [f"resource/{PACKAGE}"]),
        (f"share/{PACKAGE}", ["package.xml"]),
    ],
    install_requires=["pliant_core", "pliant_nodes", "pliant_bag", "foxglove-sdk"],
    zip_safe=True,
    maintainer="Pliant developers",
    maintainer_email="dev@pliant.invalid",
    description="Pliant live view: Foxglove WebSocket bridge and per-task markers",
    license="Apache-2.0",
    entry_points={"console_scripts": ["foxglove_bridge = pliant_viz.bridge:main",
                                      "task_markers = pliant_viz.markers:main"]},
)
