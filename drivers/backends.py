"""The backend factory: the one place where a rig's config picks its drivers.

The server imports this and `drivers.interfaces`, nothing else of `drivers`; each
backend's package is imported only when a config chooses it, so a server on the CAN rig
never loads the simulator, and one on the simulator never loads python-can. The CAN
rig's typed `[can]` config, the calibration file and the device-parameter file are
re-exported here (they import nothing but the standard library and drivers/params), so
the server reads a RIG.toml, finds its calibration and loads a lab's own device
parameters without reaching past this module. The hip test robot's plant
(drivers/sim/testrobot, numpy only) is re-exported as well, for the server's offline run
of it (server/testrobot) that steps it directly; its live loop reaches the simulated
robot through `open_robot_backend` and the `TestRobotBackend` interface.
Dataflow position: start-up of the loop process.
"""

from __future__ import annotations

from dataclasses import dataclass

from drivers.calibration_file import CalibrationFile, CalibrationFileError, calibration_path
from drivers.can.config import CanConfig, CanConfigError, load_can_config
from drivers.interfaces import ProsthesisRobotBackend, RigBackend, TestRobotBackend, WearerGait
from drivers.params.device_params_file import DeviceParams, DeviceParamsError, load_device_params
from drivers.sim.testrobot.model import STANCE, RobotState, TestRobotModel, contact_force_N
from drivers.sim.testrobot.params import TestRobotParams
from drivers.sim.testrobot.prosthesis import ProsthesisOnRobotParams
from drivers.sim.testrobot.prosthesis_rig import ProsthesisRobotRig

__all__ = [
    "DRIVERS",
    "ROBOT_DRIVERS",
    "STANCE",
    "CalibrationFile",
    "CalibrationFileError",
    "CanConfig",
    "CanConfigError",
    "DeviceParams",
    "DeviceParamsError",
    "ProsthesisOnRobotParams",
    "ProsthesisRobotRig",
    "RobotSimSettings",
    "RobotState",
    "SimSettings",
    "TestRobotModel",
    "TestRobotParams",
    "calibration_path",
    "contact_force_N",
    "load_can_config",
    "load_device_params",
    "open_backend",
    "open_prosthesis_robot_backend",
    "open_robot_backend",
]


@dataclass(frozen=True, slots=True)
class SimSettings:
    """What makes one simulated rig besides its gait; picklable, from the rig config."""

    seed: int = 1
    mismatch: float = 0.0
    """Each identified plant parameter differs from nominal by a factor in [1-m, 1+m]."""
    user_mass_kg: float = 85.0
    gait_speed_m_s: float = 1.0
    loading_factor: float = 0.9
    """The share of the normative ankle moment the simulated wearer puts on the foot."""
    period_s: float = 0.001


DRIVERS = ("sim", "can")
"""What `[rig] drivers` may say."""


def open_backend(
    drivers: str,
    sim: SimSettings,
    gait: WearerGait,
    can: CanConfig | None = None,
    calibration: CalibrationFile | None = None,
) -> RigBackend:
    """The backend a config names, not yet opened. `sim` and `gait` make the simulated
    world (its wearer walks by `gait`); `can` is the CAN rig's `[can]`, `calibration`
    where it keeps its calibration (None: in memory only). Each backend ignores what is
    not its own (the simulated rig keeps its calibration in memory)."""
    if drivers == "sim":
        from drivers.sim.backend import SimulatedBackend  # noqa: PLC0415 (chosen by config)

        return SimulatedBackend(sim, gait)
    if drivers == "can":
        if can is None:
            raise ValueError('drivers "can" needs the [can] table of the rig config')
        from drivers.can.backend import CanBackend  # noqa: PLC0415 (chosen by config)

        return CanBackend(can, calibration)
    raise ValueError(f"drivers {drivers!r} is not one of {', '.join(DRIVERS)}")


@dataclass(frozen=True, slots=True)
class RobotSimSettings:
    """What makes one simulated hip test robot; picklable, from `[testrobot]`."""

    seed: int = 1
    """Of its encoders' power-up edges and its load cell's noise (and, with the
    prosthesis, of its devices' noise and its gyroscope's bias)."""
    prosthesis: bool = False
    """The robot carries the biarticular prosthesis (`[testrobot] prosthesis`)."""
    period_s: float = 0.001
    """The loop's period: the prosthesis's simulated drives filter at it."""


ROBOT_DRIVERS = ("sim",)
"""What `[rig] drivers` may say for the hip test robot (no hardware backend yet)."""


def open_robot_backend(drivers: str, settings: RobotSimSettings) -> TestRobotBackend:
    """The hip test robot's backend a config names, not yet opened (with the
    prosthesis when `settings` say so: `open_prosthesis_robot_backend`)."""
    if settings.prosthesis:
        return open_prosthesis_robot_backend(drivers, settings)
    if drivers == "sim":
        from drivers.sim.testrobot.backend import SimulatedTestRobot  # noqa: PLC0415

        return SimulatedTestRobot(settings)
    raise _no_robot_backend(drivers)


def open_prosthesis_robot_backend(
    drivers: str, settings: RobotSimSettings
) -> ProsthesisRobotBackend:
    """The hip test robot carrying the biarticular prosthesis, not yet opened."""
    if drivers == "sim":
        from drivers.sim.testrobot.prosthesis_backend import (  # noqa: PLC0415
            SimulatedRobotWithProsthesis,
        )

        return SimulatedRobotWithProsthesis(settings)
    raise _no_robot_backend(drivers)


def _no_robot_backend(drivers: str) -> ValueError:
    return ValueError(
        f"drivers {drivers!r}: the hip test robot has only {', '.join(map(repr, ROBOT_DRIVERS))} "
        "(no hardware backend yet)"
    )
