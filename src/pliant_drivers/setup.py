from __future__ import annotations

from setuptools import find_packages, setup

PACKAGE = "pliant_drivers"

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
    description="Pliant device drivers: typed backend interfaces, entry-point discovery, sim and NDI backends",
    license="Apache-2.0",
    # The backends of this package, found like any third-party driver (one group per device kind).
    entry_points={
        "pliant.drivers.tracker": ["sim = pliant_drivers.tracker:SimTracker",
                                   "ndi = pliant_drivers.tracker:NdiTracker"],
        "pliant.drivers.needle_actuator": ["sim = pliant_drivers.actuator:SimNeedleActuator",
                                           "serial = pliant_drivers.serial_actuator:SerialNeedleActuator"],
        "pliant.drivers.finger": ["sim = pliant_drivers.fingers:SimFingers"],
    },
)
