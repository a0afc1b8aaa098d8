from __future__ import annotations

import os
from pathlib import Path

from setuptools import find_packages, setup

PACKAGE = "pliant_core"
HERE = Path(__file__).resolve().parent
CONTRACT_DIR = HERE.parent.parent / "msg_definitions"

data_files = [
    ("share/ament_index/resource_index/packages", [f"resource/{PACKAGE}"]),
    (f"share/{PACKAGE}", ["package.xml"]),
]
# The interface contract lives at the workspace top level (msg_definitions/); a colcon
# install carries a copy so that installed nodes find it without the source tree.
if CONTRACT_DIR.is_dir():
    files = sorted(os.path.relpath(p, HERE) for p in CONTRACT_DIR.iterdir() if p.is_file())
    data_files.append((f"share/{PACKAGE}/msg_definitions", files))

setup(
    name=PACKAGE,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    package_data={PACKAGE: ["py.typed"]},
    data_files=data_files,
    install_requires=["numpy", "scipy", "PyYAML"],
    zip_safe=True,
    maintainer="Pliant developers",
    maintainer_email="dev@pliant.invalid",
    description="Pliant pure core (no ROS imports)",
    license="Apache-2.0",
    python_requires=">=3.10",
)
