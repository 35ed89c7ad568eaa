"""The CAN rig's calibration: offsets applied in the devices' decoding, kept in a file.

At bring-up (`CanBackend.calibrate`) the calibration file next to the RIG.toml is read
if there is one (drivers/calibration_file.py); without a file the rig is uncalibrated,
and so it is with a file that cannot be used (corrupt, another rig's): the problem,
naming the file and the field, is the `summary` the status shows, and the rig stays
uncalibrated until a new calibration replaces the file. `apply` sets each device's
offset, so from the next frame on every reading is calibrated, and saves the file.
Dataflow position: start-up, and the end of a calibration (between ticks, while idle).
"""

from __future__ import annotations

import threading

from drivers.calibration_file import CalibrationFile, CalibrationFileError
from drivers.can.devices import CanAngleSensor, CanDrive, CanForceSensor, CanImu
from drivers.interfaces import Calibration, CalibrationOffsets

_Devices = tuple[CanDrive, CanAngleSensor, CanAngleSensor, CanForceSensor, CanImu]


class CanCalibration:
    """The CAN rig's `RigCalibration`."""

    def __init__(self, file: CalibrationFile | None) -> None:
        self.file = file
        self._calibration: Calibration | None = None
        self._summary = "none: the rig has no config file to keep one beside"
        self._devices: _Devices | None = None
        """Bound by the backend at open."""

    def bind(
        self,
        ankle_drive: CanDrive,
        ankle_encoder: CanAngleSensor,
        knee_encoder: CanAngleSensor,
        load_cell: CanForceSensor,
        imu: CanImu,
    ) -> None:
        """The devices whose decoding applies the offsets."""
        self._devices = (ankle_drive, ankle_encoder, knee_encoder, load_cell, imu)

    def load(self) -> None:
        """The file's calibration, applied; a missing or unusable file leaves the rig
        uncalibrated, with the reason in `summary`."""
        if self.file is None:
            return
        try:
            calibration = self.file.load()
        except CalibrationFileError as error:
            self._summary = f"none: {error} (ignored: calibrate to replace it)"
            return
        if calibration is None:
            self._summary = f"none: no {self.file.path.name} yet"
            return
        self._set(calibration)
        self._summary = f"taken {calibration.taken_at} ({self.file.path})"

    @property
    def calibrated(self) -> bool:
        return self._calibration is not None

    @property
    def calibration(self) -> Calibration | None:
        return self._calibration

    @property
    def summary(self) -> str:
        return self._summary

    def apply(self, calibration: Calibration) -> str:
        """The offsets from this tick on; the file written by a thread of its own.

        `apply` runs in the loop's tick, and an atomic write (temporary file, fsync,
        rename, fsync of the directory) takes milliseconds: in the tick, the next tick's
        readings came late and an idle rig latched stale_sensor. The thread's syscalls
        release the GIL, so the loop's ticks do not wait for the disk; the summary (the
        status) says when the file is written, or why it could not be."""
        self._set(calibration)
        if self.file is None:
            self._summary = f"taken {calibration.taken_at} (in memory: no config file)"
            return ""
        self._summary = f"taken {calibration.taken_at} (being saved to {self.file.path})"
        threading.Thread(
            target=self._save, args=(self.file, calibration), name="calibration-file", daemon=True
        ).start()
        return str(self.file.path)

    def _save(self, file: CalibrationFile, calibration: Calibration) -> None:
        try:
            file.save(calibration)
        except OSError as error:
            self._summary = f"taken {calibration.taken_at} (not saved: {error})"
            return
        self._summary = f"taken {calibration.taken_at} ({file.path})"

    def _set(self, calibration: Calibration) -> None:
        if self._devices is None:
            raise RuntimeError("the CAN rig is not open: its devices take no calibration yet")
        ankle_drive, ankle_encoder, knee_encoder, load_cell, imu = self._devices
        o: CalibrationOffsets = calibration.offsets
        ankle_drive.offset_rad = o.prosthesis_motor_rad
        ankle_encoder.offset_rad = o.ankle_encoder_rad
        knee_encoder.offset_rad = o.knee_encoder_rad
        load_cell.tare_N = o.load_cell_N
        imu.bias_offset_rad_s = o.gyro_bias_rad_s
        self._calibration = calibration
