"""Tracker backends: ``sim`` (noisy samples of the ground truth) and ``ndi`` (NDI Aurora /
Polaris / Vega through scikit-surgerynditracker; ``tracker_type: dummy`` needs no hardware).

Parameters read (see the magnetic_tracker table): sim — sigma, angle_sigma,
dropout_probability / dropout_fraction, dropout_mean_samples, volume_min, volume_max, seed
(the core tracker table); ndi — its own ``PARAMS`` (tracker_type, serial_port, ip_address,
romfiles, tool_index), declared by the node only when this backend is chosen.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any, ClassVar

import numpy as np
from numpy.typing import NDArray

from pliant_core.errors import ConfigError
from pliant_core.needle.devices import TrackerSample
from pliant_core.needle.task import TRACKER_PARAMS, make_tracker
from pliant_core.params import Param, resolve_table
from pliant_drivers.interfaces import DriverError

FloatArray = NDArray[np.float64]


def _missing(frame: int, reason: str) -> TrackerSample:
    return TrackerSample(np.full(3, np.nan), np.full((3, 3), np.nan), False, float("nan"), frame, reason)


class SimTracker:
    needs_truth = True

    def __init__(self, params: Mapping[str, Any]) -> None:
        known = {k: v for k, v in params.items() if k in TRACKER_PARAMS}
        self.sim = make_tracker(resolve_table(TRACKER_PARAMS, known, "tracker backend sim"))

    def sample(self, truth: FloatArray | None) -> TrackerSample:
        if truth is None:
            return _missing(self.sim.frame, "no ground truth")
        return self.sim.sample(truth)

    def close(self) -> None:
        pass


class NdiTracker:
    needs_truth = False
    # The backend's own parameters: the node declares them when this backend is chosen.
    PARAMS: ClassVar[dict[str, Param]] = {
        "tracker_type": Param("aurora", "ndi: aurora | polaris | vega | dummy",
                              choices=("aurora", "polaris", "vega", "dummy")),
        "serial_port": Param("", "ndi: serial port (empty = probe)"),
        "ip_address": Param("", "ndi: Vega IP address"),
        "romfiles": Param("", "ndi: comma-separated tool ROM files (Polaris/Vega; and dummy tools)"),
        "tool_index": Param(0, "ndi: which tool is the needle tip", 0, 64),
    }

    def __init__(self, params: Mapping[str, Any]) -> None:
        try:
            from sksurgerynditracker.nditracker import NDITracker
        except ImportError as exc:
            raise ConfigError(f"backend ndi needs scikit-surgerynditracker: {exc}") from None
        kind = str(params.get("tracker_type", "aurora"))
        settings: dict[str, Any] = {"tracker type": kind}
        roms = [r.strip() for r in str(params.get("romfiles", "")).split(",") if r.strip()]
        if roms:
            settings["romfiles"] = roms
        if params.get("serial_port"):
            settings["serial port"] = params["serial_port"]
        if params.get("ip_address"):
            settings["ip address"] = params["ip_address"]
        try:
            self.tracker = NDITracker(settings)
            if kind != "dummy":
                self.tracker.start_tracking()
        except Exception as exc:  # the library raises plain IOError / ValueError / FileNotFoundError
            raise ConfigError(f"cannot open the NDI tracker ({settings}): {exc}") from None
        self.tool = int(params.get("tool_index", 0))
        self.dummy = kind == "dummy"
        self.frame = 0

    def sample(self, truth: FloatArray | None) -> TrackerSample:
        self.frame += 1
        try:
            _, _, frames, tracking, quality = self.tracker.get_frame()
        except OSError as exc:  # ndicapy raises on a bad reply (CRC, timeout, ERROR code)
            raise DriverError(f"NDI tracker: {exc} (frame request {self.frame})") from None
        if not self.dummy:
            # get_frame does not check the reply: after a timeout or a bad CRC ndicapi keeps the
            # previous frame's data, which must not be published as a new measurement.
            import ndicapy

            err = ndicapy.ndiGetError(self.tracker._device)
            if err != ndicapy.NDI_OKAY:
                raise DriverError(f"NDI tracker: {ndicapy.ndiErrorString(err)} (frame request "
                                  f"{self.frame})")
        if self.tool >= len(tracking):
            return _missing(self.frame, "no such tool")
        m = np.asarray(tracking[self.tool], dtype=float)
        frame = int(frames[self.tool]) if np.isfinite(frames[self.tool]) and frames[self.tool] else self.frame
        if m.shape != (4, 4) or not np.all(np.isfinite(m)):
            return _missing(frame, "missing")
        # NDI reports millimetres.
        return TrackerSample(m[:3, 3] * 1e-3, m[:3, :3], True, float(quality[self.tool]) * 1e-3, frame)

    def close(self) -> None:
        try:
            if not self.dummy:
                self.tracker.stop_tracking()
            self.tracker.close()
        except Exception:  # closing a tracker that failed is not worth a traceback
            pass
