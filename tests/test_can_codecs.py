"""The CiA 402 and sensor codecs against frames written out by hand from the object
dictionary and the DBC, against cantools' own decoding, and as round trips."""

from __future__ import annotations

import math
import tomllib
from pathlib import Path

import cantools
import pytest
from cantools.database.can import Database
from hypothesis import given
from hypothesis import strategies as st

from drivers.can import cia402
from drivers.can.cia402 import Controlword, DriveState, NmtCommand
from drivers.can.config import CanConfigError, DriveConfig, SensorConfig, load_can_config
from drivers.can.pdo import DrivePdoCodec
from drivers.can.sensor_codecs import compile_sensor_codecs, load_dbc, load_sensor_codecs

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"
ANKLE = DriveConfig(
    name="ankle_drive",
    channel="drives",
    node_id=1,
    product_code=0x6050_0000,
    rated_current_A=8.0,
    encoder_counts_per_rev=4096,
)
finite = st.floats(allow_nan=False, allow_infinity=False)


def _config_sensors() -> dict[str, SensorConfig]:
    table = tomllib.loads((EXAMPLES / "rig-emulated.toml").read_text(encoding="utf-8"))
    can_table = table["can"]
    assert isinstance(can_table, dict)
    return load_can_config(can_table, EXAMPLES).sensors


def _database(text: str) -> Database:
    database = cantools.database.load_string(text, database_format="dbc")
    assert isinstance(database, Database)
    return database


# -- CiA 402 ---------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("statusword", "state"),
    [
        (0x0000, DriveState.NOT_READY_TO_SWITCH_ON),
        (0x0040, DriveState.SWITCH_ON_DISABLED),
        (0x0260, DriveState.SWITCH_ON_DISABLED),
        (0x0221, DriveState.READY_TO_SWITCH_ON),
        (0x0233, DriveState.SWITCHED_ON),
        (0x0237, DriveState.OPERATION_ENABLED),
        (0x1637, DriveState.OPERATION_ENABLED),
        (0x0217, DriveState.QUICK_STOP_ACTIVE),
        (0x021F, DriveState.FAULT_REACTION_ACTIVE),
        (0x0218, DriveState.FAULT),
        (0x0208, DriveState.FAULT),
    ],
)
def test_statusword_states(statusword: int, state: DriveState) -> None:
    assert cia402.drive_state(statusword) is state
    assert cia402.is_operation_enabled(statusword) == (state is DriveState.OPERATION_ENABLED)
    assert cia402.is_fault(statusword) == (state is DriveState.FAULT)


@given(st.integers(0, 0xFFFF))
def test_statusword_masks(statusword: int) -> None:
    state = cia402.drive_state(statusword)
    assert (state is DriveState.OPERATION_ENABLED) == (statusword & 0x6F == 0x27)
    assert (state is DriveState.FAULT) == (statusword & 0x4F == 0x08)


def test_controlword_values_and_the_walk_to_enabled() -> None:
    assert [int(c) for c in Controlword] == [0x00, 0x02, 0x06, 0x07, 0x0F, 0x80]
    walk = {
        0x0250: Controlword.SHUTDOWN,
        0x0221: Controlword.SWITCH_ON,
        0x0233: Controlword.ENABLE_OPERATION,
        0x0237: Controlword.ENABLE_OPERATION,
        0x0208: Controlword.FAULT_RESET,
        0x0217: Controlword.DISABLE_VOLTAGE,
    }
    for statusword, controlword in walk.items():
        assert cia402.controlword_towards_enabled(cia402.drive_state(statusword)) is controlword
    assert cia402.controlword_towards_enabled(DriveState.FAULT_REACTION_ACTIVE) is None


def test_object_dictionary_and_nmt() -> None:
    assert cia402.TARGET_TORQUE == (0x6071, 0)
    assert cia402.CURRENT_ACTUAL == (0x30D1, 2)
    assert cia402.MODE_CYCLIC_SYNC_TORQUE == 10
    assert cia402.heartbeat_consumer_entry(127, 50) == 0x007F_0032
    assert cia402.nmt_frame(NmtCommand.START, 1) == b"\x01\x01"
    assert cia402.nmt_frame(NmtCommand.ENTER_PRE_OPERATIONAL, 0) == b"\x80\x00"


def test_emcy_frames() -> None:
    emcy = cia402.decode_emcy(b"\x10\x23\x01\xaa\xbb\xcc\xdd\xee")
    assert (emcy.error_code, emcy.error_register, emcy.manufacturer) == (
        0x2310,
        0x01,
        b"\xaa\xbb\xcc\xdd\xee",
    )
    assert not emcy.is_reset
    assert "0x2310" in str(emcy)
    assert cia402.decode_emcy(b"\x00\x00\x00").is_reset
    assert cia402.encode_emcy(0x8130, 0x11, b"\x01") == b"\x30\x81\x11\x01\x00\x00\x00\x00"
    with pytest.raises(ValueError, match="at least 3"):
        cia402.decode_emcy(b"\x10\x23")


# -- PDOs ------------------------------------------------------------------------------------


def test_rpdo1_by_hand() -> None:
    codec = DrivePdoCodec(ANKLE, current_limit_A=30.0)
    assert codec.encode_rpdo1(0x000F, 4.0) == b"\x0f\x00\xf4\x01"  # 500 per mille of 8 A
    assert codec.encode_rpdo1(0x000F, -4.0) == b"\x0f\x00\x0c\xfe"  # -500
    assert codec.encode_rpdo1(0x0006, 0.004) == b"\x06\x00\x00\x00"  # below half a step
    assert codec.encode_rpdo1(0x000F, 1e6) == b"\x0f\x00\xa6\x0e"  # 3750 = 30 A
    assert codec.encode_rpdo1(0x000F, -math.inf) == b"\x0f\x00\x5a\xf1"  # -3750
    assert codec.encode_rpdo1(0x000F, math.nan) == b"\x0f\x00\x00\x00"
    buffer = bytearray(b"\xff" * 8)
    assert codec.encode_rpdo1_into(buffer, 0x000F, 8.0) == 1000
    assert buffer == b"\x0f\x00\xe8\x03\xff\xff\xff\xff"
    assert codec.decode_rpdo1(b"\x0f\x00\xe8\x03") == (0x000F, 8.0)


def test_rpdo1_saturates_at_int16_without_a_limit() -> None:
    codec = DrivePdoCodec(ANKLE)
    assert codec.encode_rpdo1(0x000F, 1e9) == b"\x0f\x00\xff\x7f"
    assert codec.encode_rpdo1(0x000F, -1e9) == b"\x0f\x00\x00\x80"


def test_tpdos_by_hand() -> None:
    codec = DrivePdoCodec(ANKLE)
    statusword, position_rad = codec.decode_tpdo1(b"\x37\x02\x00\x10\x00\x00")
    assert statusword == 0x0237
    assert position_rad == pytest.approx(2.0 * math.pi)  # 4096 counts
    assert codec.decode_tpdo1(b"\x08\x02\xff\xff\xff\xff") == (0x0208, -2.0 * math.pi / 4096)
    velocity_rad_s, current_A = codec.decode_tpdo2(b"\xe8\x03\x00\x00\x24\xfa\xff\xff")
    assert velocity_rad_s == pytest.approx(1000.0 * 2.0 * math.pi / 60.0)
    assert current_A == pytest.approx(-1.5)
    assert codec.encode_tpdo1(0x0237, -math.pi) == b"\x37\x02\x00\xf8\xff\xff"
    assert codec.encode_tpdo2(1000.0 * 2.0 * math.pi / 60.0, -1.5) == (
        b"\xe8\x03\x00\x00\x24\xfa\xff\xff"
    )
    assert codec.encode_tpdo2(math.nan, math.inf) == b"\x00\x00\x00\x00\xff\xff\xff\x7f"


@given(
    current_A=finite,
    limit_A=st.floats(0.0, 200.0),
    rated_A=st.floats(0.5, 20.0),
)
def test_target_torque_round_trip_and_saturation(
    current_A: float, limit_A: float, rated_A: float
) -> None:
    drive = DriveConfig("d", "drives", 1, 0, rated_A, 4096)
    codec = DrivePdoCodec(drive, current_limit_A=limit_A)
    per_mille = codec.target_torque_per_mille(current_A)
    assert -(1 << 15) <= per_mille < 1 << 15
    _, decoded_A = codec.decode_rpdo1(codec.encode_rpdo1(0x000F, current_A))
    step_A = rated_A / 1000.0
    assert abs(decoded_A) <= limit_A + 1e-9
    assert codec.current_limit_A <= limit_A + 1e-9
    assert codec.current_limit_A >= min(limit_A, 32767 * step_A) - step_A
    expected_A = max(-codec.current_limit_A, min(codec.current_limit_A, current_A))
    assert abs(decoded_A - expected_A) <= step_A / 2.0 + 1e-9


@given(position_rad=st.floats(-1e5, 1e5), velocity_rad_s=st.floats(-2e3, 2e3))
def test_tpdo_round_trips(position_rad: float, velocity_rad_s: float) -> None:
    codec = DrivePdoCodec(ANKLE)
    current_A = velocity_rad_s / 50.0
    statusword, decoded_rad = codec.decode_tpdo1(codec.encode_tpdo1(0x0237, position_rad))
    assert statusword == 0x0237
    assert abs(decoded_rad - position_rad) <= math.pi / 4096 + 1e-9
    decoded_rad_s, decoded_A = codec.decode_tpdo2(codec.encode_tpdo2(velocity_rad_s, current_A))
    assert abs(decoded_rad_s - velocity_rad_s) <= math.pi / 60.0 + 1e-9  # half an rpm
    assert abs(decoded_A - current_A) <= 0.5e-3 + 1e-12


# -- sensors ---------------------------------------------------------------------------------


def test_example_dbc_frames_by_hand() -> None:
    codecs = load_sensor_codecs(
        load_can_config(
            tomllib.loads((EXAMPLES / "rig-emulated.toml").read_text(encoding="utf-8"))["can"],
            EXAMPLES,
        )
    )
    assert {role: hex(c.frame_id) for role, c in codecs.items()} == {
        "ankle_encoder": "0x110",
        "knee_encoder": "0x111",
        "load_cell": "0x120",
        "imu": "0x130",
    }
    assert codecs["ankle_encoder"].decode(b"\x50\xc3\x00\x00") == pytest.approx((0.5,))
    assert codecs["knee_encoder"].decode(b"\xb0\x3c\xff\xff") == pytest.approx((-0.5,))
    assert codecs["load_cell"].decode(b"\xc7\xcf\xff\xff") == pytest.approx((-123.45,))
    imu = codecs["imu"]
    assert imu.fields == ("angular_velocity_rad_s", "accel_forward_m_s2", "accel_along_shank_m_s2")
    assert imu.decode(b"\xe8\x03\xf4\xff\x3a\x07") == pytest.approx((1.0, -0.06, 9.25))
    assert imu.encode((1.0, -0.06, 9.25)) == b"\xe8\x03\xf4\xff\x3a\x07"
    assert codecs["load_cell"].encode((-123.45,)) == b"\xc7\xcf\xff\xff"
    with pytest.raises(ValueError, match="ShankImu: 4 data bytes"):
        imu.decode(b"\x00\x00\x00\x00")


def test_example_dbc_resolution_is_finer_than_the_sensors() -> None:
    database = load_dbc(EXAMPLES / "rig-sensors.dbc")
    scale = {s.name: s.scale for m in database.messages for s in m.signals}
    assert scale["AnkleAngle"] < 2.0 * math.pi / 16384
    assert scale["CableForce"] <= 0.1
    assert scale["GyroSagittal"] <= 1e-3


@given(st.data())
def test_example_codecs_equal_cantools(data: st.DataObject) -> None:
    database = load_dbc(EXAMPLES / "rig-sensors.dbc")
    codecs = compile_sensor_codecs(database, _config_sensors())
    for codec in codecs.values():
        frame = data.draw(st.binary(min_size=codec.length, max_size=codec.length))
        theirs = database.get_message_by_name(codec.message).decode(frame, decode_choices=False)
        assert isinstance(theirs, dict)
        sensor = _config_sensors()[codec.role]
        message = database.get_message_by_name(codec.message)
        expected = []
        for field in codec.fields:
            signal = message.get_signal_by_name(sensor.signals[field])
            value = theirs[signal.name]
            assert isinstance(value, float | int)
            assert signal.minimum is not None  # the example gives every range
            assert signal.maximum is not None
            inside = signal.minimum <= value <= signal.maximum
            expected.append(value if inside else math.nan)  # outside [min|max]: no reading
        assert codec.decode(frame) == pytest.approx(expected, rel=1e-12, abs=1e-12, nan_ok=True)


MIXED_DBC = """VERSION ""
NS_ :
BS_:
BU_: Node
BO_ 2147483905 Mixed: 8 Node
 SG_ Speed : 7|16@0+ (0.25,-100) [0|0] "m/s" Node
 SG_ Level : 16|8@1- (1,0) [0|0] "" Node
 SG_ Pressure : 31|32@0- (0.001,5) [0|0] "Pa" Node
 SG_ Spare : 56|8@1+ (1,0) [0|0] "" Node
BO_ 300 Floaty: 8 Node
 SG_ Ratio : 0|32@1- (2,1) [0|0] "" Node
 SG_ Wide : 32|32@1+ (1,0) [0|0] "" Node
SIG_VALTYPE_ 300 Ratio : 1;
"""


def _mixed_sensors() -> dict[str, SensorConfig]:
    return {
        "imu": SensorConfig(
            "imu",
            "Mixed",
            {
                "angular_velocity_rad_s": "Pressure",
                "accel_forward_m_s2": "Speed",
                "accel_along_shank_m_s2": "Level",
            },
        ),
        "load_cell": SensorConfig("load_cell", "Floaty", {"force_N": "Ratio"}),
    }


def test_mixed_byte_orders_by_hand() -> None:
    codecs = compile_sensor_codecs(_database(MIXED_DBC), _mixed_sensors())
    imu = codecs["imu"]
    assert imu.is_extended_id
    assert imu.frame_id == 0x101
    # Speed big-endian u16 0x0190 = 400 -> 0; Level i8 -2; Pressure big-endian i32 1000 -> 6
    frame = b"\x01\x90\xfe\x00\x00\x03\xe8\x00"
    assert imu.decode(frame) == pytest.approx((6.0, 0.0, -2.0))
    assert imu.encode((6.0, 0.0, -2.0)) == frame
    assert codecs["load_cell"].decode(b"\x00\x00\x40\x40\x00\x00\x00\x00") == pytest.approx(
        (7.0,)  # float 3.0 x 2 + 1
    )


@given(st.binary(min_size=8, max_size=8))
def test_mixed_codecs_equal_cantools(frame: bytes) -> None:
    database = _database(MIXED_DBC)
    codec = compile_sensor_codecs(database, _mixed_sensors())["imu"]
    theirs = database.get_message_by_name("Mixed").decode(frame)
    assert isinstance(theirs, dict)
    expected = [theirs["Pressure"], theirs["Speed"], theirs["Level"]]
    assert codec.decode(frame) == pytest.approx(expected, rel=1e-12, abs=1e-12)


@given(
    gyro=st.floats(-30.0, 30.0), forward=st.floats(-150.0, 150.0), along=st.floats(-150.0, 150.0)
)
def test_sensor_encode_equals_cantools_and_round_trips(
    gyro: float, forward: float, along: float
) -> None:
    database = load_dbc(EXAMPLES / "rig-sensors.dbc")
    imu = compile_sensor_codecs(database, _config_sensors())["imu"]
    frame = imu.encode((gyro, forward, along))
    theirs = database.get_message_by_name("ShankImu").encode(
        {"GyroSagittal": gyro, "AccelForward": forward, "AccelAlongShank": along}
    )
    decoded = imu.decode(frame)
    assert decoded == pytest.approx(imu.decode(theirs), abs=1e-3 + 1e-9)
    assert abs(decoded[0] - gyro) <= 0.5e-3 + 1e-9
    assert abs(decoded[1] - forward) <= 2.5e-3 + 1e-9
    assert abs(decoded[2] - along) <= 2.5e-3 + 1e-9


def test_sensor_encode_saturates_at_the_dbc_range_and_zeroes_nan() -> None:
    codecs = compile_sensor_codecs(load_dbc(EXAMPLES / "rig-sensors.dbc"), _config_sensors())
    # [-32|32] rad/s and [-156.9|156.9] m/s^2: 32000 and -31380 raw
    frame = codecs["imu"].encode((1e9, -1e9, math.nan))
    gyro, forward = (32000).to_bytes(2, "little"), (-31380).to_bytes(2, "little", signed=True)
    assert frame == gyro + forward + b"\0\0"
    assert codecs["imu"].decode(frame) == pytest.approx((32.0, -156.9, 0.0))
    with pytest.raises(ValueError, match="2 values"):
        codecs["imu"].encode((1.0, 2.0))


def test_a_value_outside_the_dbc_range_decodes_to_nan() -> None:
    """The raw extremes lie outside the example's [min|max]: a sensor's "no reading"."""
    codecs = compile_sensor_codecs(load_dbc(EXAMPLES / "rig-sensors.dbc"), _config_sensors())
    imu = codecs["imu"]
    gyro_max = (32767).to_bytes(2, "little", signed=True)  # 32.767 rad/s > 32
    decoded = imu.decode(gyro_max + (1962).to_bytes(2, "little") + (0).to_bytes(2, "little"))
    assert math.isnan(decoded[0])
    assert decoded[1:] == pytest.approx((9.81, 0.0))
    encoder = codecs["ankle_encoder"]
    assert encoder.decode((320000).to_bytes(4, "little", signed=True)) == pytest.approx((3.2,))
    assert math.isnan(encoder.decode((320001).to_bytes(4, "little", signed=True))[0])


def test_each_example_codecs_invalid_frame_decodes_to_nan_in_every_field() -> None:
    codecs = compile_sensor_codecs(load_dbc(EXAMPLES / "rig-sensors.dbc"), _config_sensors())
    assert set(codecs) == {"ankle_encoder", "knee_encoder", "load_cell", "imu"}
    for codec in codecs.values():
        assert all(math.isnan(value) for value in codec.decode(codec.invalid_frame())), codec


def test_a_signal_without_values_outside_its_range_has_no_invalid_frame() -> None:
    """Mixed's signals give no [min|max] ([0|0]: unbounded), so no raw value is outside
    them; a float signal's invalid value is NaN itself."""
    codecs = compile_sensor_codecs(_database(MIXED_DBC), _mixed_sensors())
    with pytest.raises(ValueError, match="signal 'Pressure' has no raw value outside"):
        codecs["imu"].invalid_frame()
    assert math.isnan(codecs["load_cell"].decode(codecs["load_cell"].invalid_frame())[0])


def test_missing_message_is_named() -> None:
    sensors = _config_sensors()
    sensors["load_cell"] = SensorConfig("load_cell", "HeelForce", {"force_N": "CableForce"})
    with pytest.raises(
        CanConfigError, match=r"no message 'HeelForce' in rig-sensors\.dbc"
    ) as error:
        compile_sensor_codecs(load_dbc(EXAMPLES / "rig-sensors.dbc"), sensors, "rig-sensors.dbc")
    assert error.value.field == "can.sensors.load_cell.message"


def test_missing_signal_is_named() -> None:
    sensors = _config_sensors()
    sensors["imu"] = SensorConfig(
        "imu",
        "ShankImu",
        {
            "angular_velocity_rad_s": "GyroSagittal",
            "accel_forward_m_s2": "AccelForwards",
            "accel_along_shank_m_s2": "AccelAlongShank",
        },
    )
    with pytest.raises(CanConfigError, match="no signal 'AccelForwards' in message 'ShankImu'"):
        compile_sensor_codecs(load_dbc(EXAMPLES / "rig-sensors.dbc"), sensors)


@pytest.mark.parametrize(
    ("signal_line", "problem"),
    [
        (' SG_ Force : 3|16@1- (1,0) [0|0] "N" Node', "16 bits from bit 3"),
        (' SG_ Force : 0|24@1- (1,0) [0|0] "N" Node', "24 bits from bit 0"),
        (' SG_ Force : 0|16@0- (1,0) [0|0] "N" Node', "16 bits from bit 0 \\(big_endian\\)"),
        (' SG_ Force m1 : 8|16@1- (1,0) [0|0] "N" Node', "multiplexed"),
    ],
)
def test_signals_that_cannot_be_precompiled_are_named(signal_line: str, problem: str) -> None:
    text = (
        'VERSION ""\nNS_ :\nBS_:\nBU_: Node\nBO_ 288 LoadCell: 4 Node\n'
        ' SG_ Mux M : 24|8@1+ (1,0) [0|0] "" Node\n' + signal_line + "\n"
    )
    sensors = {"load_cell": SensorConfig("load_cell", "LoadCell", {"force_N": "Force"})}
    with pytest.raises(CanConfigError, match=f"signal 'Force' of message 'LoadCell'.*{problem}"):
        compile_sensor_codecs(_database(text), sensors)


def test_unreadable_dbc_is_named(tmp_path: Path) -> None:
    with pytest.raises(CanConfigError, match=r"can\.sensors\.dbc: .*missing\.dbc"):
        load_dbc(tmp_path / "missing.dbc")
