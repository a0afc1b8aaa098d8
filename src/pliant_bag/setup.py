from __future__ import annotations

from setuptools import find_packages, setup

PACKAGE = "pliant_bag"

setup(
    name=PACKAGE,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    package_data={PACKAGE: ["py.typed"]},
    data_files=[
        ("share/ament_index/resource_index/packages", [f"resource/{PACKAGE}"]),
        (f"share/{PACKAGE}", ["package.xml"]),
    ],
    install_requires=["pliant_core", "rosbags", "mcap"],
    zip_safe=True,
    maintainer="Pliant developers",
    maintainer_email="dev@pliant.invalid",
    description="Pliant bag tools: recorder and player nodes, info, export, convert, recovery, their CLI",
    license="Apache-2.0",
    entry_points={"console_scripts": ["recorder = pliant_bag.recorder:main", "player = pliant_bag.player:main"]},
)
