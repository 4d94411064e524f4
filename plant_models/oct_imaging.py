"""The intraoperative OCT: volumes on request, with the paper's timing and depth error (SPEC §7).

A volume of 128 x 512 A-scans at 27,000 A-scans/s takes 2.43 s to scan; processing it (needle
segmentation and tip prediction, [paper ref. 27]) takes about 0.4 s more [paper]. The reading is
the signed tip-to-surface distance along the needle (positive above the surface) of the moment
half-way through the scan, with the tip-prediction error: Gaussian, clipped at the paper's
16.5 um maximum. It reaches the controller when processing ends, stamped with the scan's
mid-time (so its age is honest); the closed loop hands it to the safety core as an
``OctReading``.

:class:`OctScanner` is the mutable scanner of one run: :meth:`request` starts a volume if none
is in progress, :meth:`observe` gives it the true distance every loop (it keeps the one at
mid-scan), :meth:`latest` is the newest reading delivered by a time. The engine handles one
volume at a time, scan then processing. Faults act per volume
(:class:`VolumeFault`): a volume may be lost, carry an outlier error, or arrive late.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from safety_core.validation import require_non_negative, require_positive


@dataclass(frozen=True, kw_only=True, slots=True)
class OctParams:
    a_scans_per_s: float = 27_000.0
    b_scans: int = 128
    a_scans_per_b_scan: int = 512
    """128 x 512 A-scans of 1024 pixels each [paper]."""
    processing_s: float = 0.4
    """Needle reconstruction and tip prediction per volume on the GPU [paper]."""
    processing_jitter_s: float = 0.05
    """Uniform jitter on the processing time [assumed]."""
    depth_error_sd_m: float = 5.5e-6
    max_depth_error_m: float = 16.5e-6
    """The tip prediction's error: Gaussian of a third of the paper's maximum, clipped at it."""

    def __post_init__(self) -> None:
        require_positive("a_scans_per_s", self.a_scans_per_s)
        require_positive("b_scans", self.b_scans)
        require_positive("a_scans_per_b_scan", self.a_scans_per_b_scan)
        require_non_negative("processing_s", self.processing_s)
        require_non_negative("processing_jitter_s", self.processing_jitter_s)
        require_non_negative("depth_error_sd_m", self.depth_error_sd_m)
        require_non_negative("max_depth_error_m", self.max_depth_error_m)

    @property
    def scan_s(self) -> float:
        """How long one volume takes to scan (2.43 s at the paper's settings)."""
        return self.b_scans * self.a_scans_per_b_scan / self.a_scans_per_s


@dataclass(frozen=True, slots=True)
class VolumeFault:
    """What faults do to one volume."""

    lost: bool = False
    outlier_m: float = 0.0
    """Added to the reading's distance (a failed segmentation)."""
    extra_latency_s: float = 0.0


NO_FAULT = VolumeFault()


@dataclass(slots=True)
class _Volume:
    start_s: float
    mid_s: float
    ready_s: float
    fault: VolumeFault
    distance_m: float | None = None


class OctScanner:
    """The OCT of one run; its errors draw from the run's OCT generator."""

    def __init__(self, params: OctParams, rng: np.random.Generator) -> None:
        self.params = params
        self._rng = rng
        self._scanning: _Volume | None = None
        self._processing: list[_Volume] = []
        self._latest: tuple[float, float] | None = None
        """(distance, mid-scan time) of the newest delivered volume."""
        self.volumes_started = 0
        self.volumes_delivered = 0

    @property
    def busy(self) -> bool:
        """One volume at a time, scanned then processed (the paper's step: "cube scan, and
        process"): a request while one is in scan or processing is ignored."""
        return self._scanning is not None or bool(self._processing)

    def request(self, now_s: float, fault: VolumeFault = NO_FAULT) -> bool:
        """Start a volume at ``now_s`` unless one is in scan or processing; True if one
        started."""
        if self.busy:
            return False
        p = self.params
        jitter = p.processing_jitter_s * float(self._rng.uniform(-1.0, 1.0))
        end = now_s + p.scan_s
        ready = end + max(0.0, p.processing_s + jitter) + fault.extra_latency_s
        self._scanning = _Volume(now_s, now_s + 0.5 * p.scan_s, ready, fault)
        self.volumes_started += 1
        return True

    def observe(self, now_s: float, true_distance_m: float, delivering: bool = True) -> None:
        """The true tip-to-surface distance at loop time ``now_s``; ``delivering`` False: the
        engine is down (a fault), and every volume in flight is lost."""
        if not delivering:
            self._scanning = None
            self._processing.clear()
            return
        volume = self._scanning
        if volume is not None and volume.distance_m is None and now_s >= volume.mid_s:
            p = self.params
            error = float(self._rng.normal(0.0, p.depth_error_sd_m))
            error = max(-p.max_depth_error_m, min(p.max_depth_error_m, error))
            volume.distance_m = true_distance_m + error + volume.fault.outlier_m
        if volume is not None and now_s >= volume.start_s + self.params.scan_s:
            self._scanning = None
            if volume.distance_m is not None and not volume.fault.lost:
                self._processing.append(volume)
        for done in [v for v in self._processing if v.ready_s <= now_s]:
            self._processing.remove(done)
            if self._latest is None or done.mid_s > self._latest[1]:
                self._latest = (float(done.distance_m), done.mid_s)  # type: ignore[arg-type]
                self.volumes_delivered += 1

    def latest(self) -> tuple[float, float] | None:
        """The newest reading delivered so far, (distance m, mid-scan time s); None before the
        first."""
        return self._latest

    def age_s(self, now_s: float) -> float:
        """Age of the newest delivered reading (inf before the first)."""
        return math.inf if self._latest is None else now_s - self._latest[1]
