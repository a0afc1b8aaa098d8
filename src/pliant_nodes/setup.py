from __future__ import annotations

from setuptools import find_packages, setup

PACKAGE = "pliant_nodes"

# Every node is a console script; colcon installs them under lib/<package>/ so that
# the orchestrator (and `ros2 run`, where it exists) can start them by package + executable.
NODES = {
    "pliant_probe": "pliant_nodes.probe:main",
    "deformable_sim": "pliant_nodes.deformable_sim:main",
    "shape_planner": "pliant_nodes.shape_planner:main",
    "finger_controller": "pliant_nodes.finger_controller:main",
    "target_finger_controller": "pliant_nodes.target_finger_controller:main",
    "target_planner": "pliant_nodes.target_planner:main",
    "needle_actuator": "pliant_nodes.needle_actuator:main",
    "magnetic_tracker": "pliant_nodes.magnetic_tracker:main",
    "needle_ekf": "pliant_nodes.needle_ekf:main",
    "needle_controller": "pliant_nodes.needle_controller:main",
    "needle_target": "pliant_nodes.needle_target:main",
    "needle_monitor": "pliant_nodes.needle_monitor:main",
    "finger_driver": "pliant_nodes.finger_driver:main",
    "pliant_container": "pliant_nodes.container:main",
    "fuzzer": "pliant_nodes.fuzzer:main",
}

# The node classes, for composition: a pliant_container process creates them by these names
# (one process, several nodes; see pliant_nodes.container).
COMPONENTS = {
    "pliant_probe": "pliant_nodes.probe:Probe",
    "deformable_sim": "pliant_nodes.deformable_sim:DeformableSim",
    "shape_planner": "pliant_nodes.shape_planner:ShapePlanner",
    "finger_controller": "pliant_nodes.finger_controller:FingerControllerNode",
    "target_finger_controller": "pliant_nodes.target_finger_controller:TargetFingerController",
    "target_planner": "pliant_nodes.target_planner:TargetPlanner",
    "needle_actuator": "pliant_nodes.needle_actuator:NeedleActuator",
    "magnetic_tracker": "pliant_nodes.magnetic_tracker:MagneticTracker",
    "needle_ekf": "pliant_nodes.needle_ekf:NeedleEkfNode",
    "needle_controller": "pliant_nodes.needle_controller:NeedleController",
    "needle_target": "pliant_nodes.needle_target:NeedleTarget",
    "needle_monitor": "pliant_nodes.needle_monitor:NeedleMonitor",
    "finger_driver": "pliant_nodes.finger_driver:FingerDriver",
}

setup(
    name=PACKAGE,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    package_data={PACKAGE: ["py.typed"]},
    data_files=[
        ("share/ament_index/resource_index/packages", [f"resource/{PACKAGE}"]),
        (f"share/{PACKAGE}", ["package.xml"]),
    ],
    install_requires=["pliant_core", "pliant_drivers"],
    zip_safe=True,
    maintainer="Pliant developers",
    maintainer_email="dev@pliant.invalid",
    description="Pliant ROS 2 nodes",
    license="Apache-2.0",
    entry_points={
        "console_scripts": [f"{name} = {target}" for name, target in NODES.items()],
        "pliant.components": [f"{name} = {target}" for name, target in COMPONENTS.items()],
    },
)
