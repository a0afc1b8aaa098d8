"""An example third-party driver: what a lab copies to add its own tracker to Pliant.

The only link to Pliant is the entry point below (group ``pliant.drivers.tracker``); after
``pip install`` (or colcon build) the magnetic_tracker node finds it by name:
``--set magnetic_tracker.backend=example_csv``.
"""

from __future__ import annotations

from setuptools import find_packages, setup

PACKAGE = "pliant_example_tracker"

setup(
    name=PACKAGE,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    package_data={PACKAGE: ["py.typed"]},
    data_files=[
        ("share/ament_index/resource_index/packages", [f"resource/{PACKAGE}"]),
        (f"share/{PACKAGE}", ["package.xml"]),
    ],
    install_requires=["pliant_drivers"],
    zip_safe=True,
    maintainer="Pliant developers",
    maintainer_email="dev@pliant.invalid",
    description="Example Pliant tracker backend: replays tip positions from a CSV file",
    license="Apache-2.0",
    entry_points={"pliant.drivers.tracker": ["example_csv = pliant_example_tracker.csv_tracker:CsvTracker"]},
)
