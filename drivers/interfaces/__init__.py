"""The hardware boundary: what a controller may read from and write to a rig.

Every device of a rig, simulated or on the CAN bus, implements one of these small
interfaces; the server reaches the hardware only through them (and the backend factory,
drivers/backends.py). The bypass rig's devices and backend: `rig.py`; the hip test
robot's: `testrobot.py`. Both are re-exported here.
Dataflow position: `read sensors` and `write commands` of the server loop.
"""

from drivers.interfaces.rig import (
    DEVICE_NAMES,
    AngleReading,
    AngleSensor,
    BackendFault,
    BusCounts,
    Calibration,
    CalibrationOffsets,
    DriverNotAnsweringError,
    ForceReading,
    ForceSensor,
    Imu,
    ImuSample,
    LegSegments,
    MotorDrive,
    MotorDriveState,
    RigBackend,
    RigCalibration,
    RigDevices,
    SimulationControls,
    SimulationTruth,
    WearerGait,
)
from drivers.interfaces.testrobot import (
    LOWER_SWITCH_BIT,
    ROTARY_HOME_SWITCH_BIT,
    UPPER_SWITCH_BIT,
    ProsthesisFoot,
    ProsthesisRobotBackend,
    RobotReadings,
    RobotSensorLayout,
    TestRobotBackend,
)
from drivers.params.ankle_prosthesis import AnkleProsthesisParams
from drivers.params.bowden_actuator import BowdenActuatorParams
from drivers.sim.testrobot.params import TestRobotParams

__all__ = [
    "DEVICE_NAMES",
    "LOWER_SWITCH_BIT",
    "ROTARY_HOME_SWITCH_BIT",
    "UPPER_SWITCH_BIT",
    "AngleReading",
    "AngleSensor",
    "AnkleProsthesisParams",
    "BackendFault",
    "BowdenActuatorParams",
    "BusCounts",
    "Calibration",
    "CalibrationOffsets",
    "DriverNotAnsweringError",
    "ForceReading",
    "ForceSensor",
    "Imu",
    "ImuSample",
    "LegSegments",
    "MotorDrive",
    "MotorDriveState",
    "ProsthesisFoot",
    "ProsthesisRobotBackend",
    "RigBackend",
    "RigCalibration",
    "RigDevices",
    "RobotReadings",
    "RobotSensorLayout",
    "SimulationControls",
    "SimulationTruth",
    "TestRobotBackend",
    "TestRobotParams",
    "WearerGait",
]
