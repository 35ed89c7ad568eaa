"""What the loop process needs to build one rig, of any rig type: `RigSpec`.

The rig config (server/rig_config.py) or the command line builds it; the server passes it
to the loop process, which hands it to the rig type's loop body (server/rig_types.py).
Its fields are the bus side's (name, type, parameters and their table, limits, period)
and those of the bypass rig's backends (CAN, simulation, calibration, device
parameters); a rig type's own settings ride in `rig_settings`.
Dataflow position: start-up, between the configuration and the loop process.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from drivers.backends import CalibrationFile, CanConfig, calibration_path
from server.calibration import CalibrationLimits
from server.params import PARAM_TABLE, ControlParams, ParamTable
from server.safety import SafetyLimits
from server.stack import ControllerKind


@dataclass(frozen=True, slots=True)
class RigSpec:
    """Everything the loop process needs to build its rig; picklable."""

    rig: str = "demo"
    rig_type: str = "bypass"
    """`[rig] type` of the rig config: which rig type's loop body, backends, parameters
    and telemetry (server/rig_types.py)."""
    rig_settings: Any = None
    """The rig type's own settings (its section of the rig config, `[testrobot]` for the
    test robot), decoded by the rig type; None: the bypass rig, which has none."""
    drivers: str = "sim"
    """The backend, `[rig] drivers` of the rig config (drivers/backends.py)."""
    can: CanConfig | None = None
    """The CAN rig's channels, drives and sensor nodes (`[can]`), for `drivers = "can"`."""
    params: Any = field(default_factory=ControlParams)
    """The operator parameters, of the rig type's own dataclass (`ControlParams` for the
    bypass rig)."""
    param_table: ParamTable = PARAM_TABLE
    """The rig's parameter ranges and slew rates (server/params.py): the controllers'
    own, or narrower where a lab allows less."""
    limits: SafetyLimits = field(default_factory=SafetyLimits)
    controller: ControllerKind = ControllerKind.FF_PISF
    seed: int = 1
    """Of the simulated rig (`[sim]`): its noise and its wearer."""
    mismatch: float = 0.0
    """Of the simulated rig: how far its plant is from the nominal parameters."""
    period_s: float = 0.001
    stop_ramp_s: float = 0.5
    realtime: bool = True
    """Ask for SCHED_FIFO, a pinned CPU and locked memory (server/realtime.py)."""
    cpu: int | None = None
    """The CPU to pin the loop to; None: the last one. Two loops on one machine need two."""
    design_cache: Path | None = None
    """Where the controller designs are kept (server/control/design_cache.py); None:
    $XDG_CACHE_HOME/biartic/designs."""
    config_file: Path | None = None
    """The RIG.toml it came from: its calibration is kept beside it
    (`RIG.calibration.toml`); None: in memory only."""
    calibration: CalibrationLimits = field(default_factory=CalibrationLimits)
    """How long a calibration collects and how still the rig must be."""
    device_params_file: Path | None = None
    """A lab's own device parameters (drivers/params/device_params_file.py), in place of
    the backend's nominal ones in what the controllers are designed from and what the
    sensing and the gate believe; None: the nominal ones. The server checks it at
    start-up, so a bad file fails before the loop process starts; the loop reads it
    again before it opens the backend."""

    @property
    def calibration_file(self) -> CalibrationFile | None:
        if self.config_file is None:
            return None
        return CalibrationFile(calibration_path(self.config_file), self.rig)
