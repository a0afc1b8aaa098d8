"""The device interfaces a driver node talks to.

No ROS here: a backend is plain Python, so a lab can write and test one without a graph, and
ship it as its own pip package (entry-point groups ``pliant.drivers.tracker``,
``pliant.drivers.needle_actuator`` and ``pliant.drivers.finger``).

A backend class is constructed with the node's parameters (a mapping; each backend reads the
keys it documents and ignores the rest) and raises ``ConfigError`` with the reason when it
cannot work with them (a missing port, a bad ROM file, …).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np
from numpy.typing import NDArray

from pliant_core.errors import PliantError
from pliant_core.needle.devices import TrackerSample

FloatArray = NDArray[np.float64]

__all__ = ["ActuatorReading", "DriverError", "FingerBackend", "FingerReading", "NeedleActuatorBackend",
           "TrackerBackend", "TrackerSample"]


class DriverError(PliantError, RuntimeError):
    """The device failed, refused a command or stopped answering; the message says how."""


@runtime_checkable
class TrackerBackend(Protocol):
    """A pose tracker (one tool): one sample per call, stamped by the node at capture."""

    #: True for a simulated tracker that samples the ground truth it is given.
    needs_truth: bool

    def sample(self, truth: FloatArray | None) -> TrackerSample:
        """Capture one sample; ``truth`` is the true 4 × 4 tip pose (sim) or None."""
        ...

    def close(self) -> None:
        """Release the device (port, socket); called once, at shutdown."""
        ...


@dataclass(frozen=True)
class ActuatorReading:
    """The needle stage's measured state."""

    insertion: float          # m, stage position
    rotation: float           # rad
    insertion_speed: float    # m/s
    rotation_speed: float     # rad/s


@runtime_checkable
class NeedleActuatorBackend(Protocol):
    """The needle's two axes: insertion and rotation.

    The node enforces every limit (speed, acceleration, travel, timeout, e-stop) before
    calling :meth:`drive`; a backend only carries out safe speeds.
    """

    def enable(self) -> None:
        """Called once, after configuration: the device may move from now on (at rest)."""
        ...

    def drive(self, insertion_speed: float, rotation_speed: float, dt: float) -> ActuatorReading:
        """Command these speeds (m/s, rad/s) for the next ``dt`` s; returns the measured state."""
        ...

    def stop(self) -> None:
        """Zero speed now (command timeout, e-stop, error, shutdown)."""
        ...

    def close(self) -> None:
        """Release the device; called once, at shutdown, after :meth:`stop`."""
        ...

    def tip_pose(self) -> FloatArray | None:
        """The true tip pose (4 × 4) where the backend knows it (simulation), else None."""
        ...


@dataclass(frozen=True)
class FingerReading:
    """The fingers' measured state, one row per finger."""

    positions: FloatArray    # (n, 2) m
    velocities: FloatArray   # (n, 2) m/s
    forces: FloatArray       # (n, 2) N, applied on the object


@runtime_checkable
class FingerBackend(Protocol):
    """A set of planar fingers.

    The node validates every command (finite, known fingers, within force limit and reach)
    and holds the fingers on a command timeout.
    """

    n_fingers: int

    def enable(self) -> None:
        """Called once, after configuration: the fingers may move from now on."""
        ...

    def command(self, fingers: list[int], values: FloatArray, mode: str) -> None:
        """Position targets (m, ``mode`` "position") or forces (N, "force") for ``fingers``."""
        ...

    def step(self, dt: float) -> FingerReading:
        """Advance / read the device over the next ``dt`` s."""
        ...

    def hold(self) -> None:
        """Hold every finger where it is (timeout, error, shutdown)."""
        ...

    def close(self) -> None:
        """Release the device; called once, at shutdown, after :meth:`hold`."""
        ...
