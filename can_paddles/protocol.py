"""ODrive CANSimple codec: CAN frames <-> typed messages.

The layouts live in ``odrive_cansimple.dbc`` (one axis, node id 0); cantools
encodes and decodes them. This module adds what a DBC cannot say:

* the node id, applied at run time as ``arbitration_id = node_id << 5 | cmd_id``;
* Python enums for the axis state, control mode, input mode and error bits;
* validation on receive: a frame that is not a well-formed message of the DBC
  is returned as a :class:`Rejection` with a :class:`RejectReason`, never raised;
* requests: an RTR frame, or a data frame with an empty payload, for a message the
  drive sends (``Get_*``, Heartbeat) decodes as a :class:`Request` (0.6 docs, "CAN
  Protocol": "A message with RTR=0 and an empty payload can also be used"; 0.5.x
  ``can_simple.cpp``: ``if (msg.rtr || msg.len == 0)``).

Everything here is pure: no bus, no clock.
"""

from __future__ import annotations

import enum
import functools
import math
from collections import Counter
from dataclasses import dataclass, field, fields
from importlib import resources
from typing import Any, ClassVar, cast

import can
import cantools
from cantools.database.can import Database
from cantools.database.can import Message as DbcMessage

__all__ = [
    "DBC_PATH",
    "MAX_NODE_ID",
    "NODE_ID_BITS",
    "UNADDRESSED_NODE_ID",
    "AxisError",
    "AxisState",
    "BusVoltageCurrent",
    "CanFrameCounters",
    "CanSimpleCodec",
    "ClearErrors",
    "CmdId",
    "ControlMode",
    "EncoderEstimates",
    "Estop",
    "FirmwareVersion",
    "Frame",
    "GetError",
    "GetIq",
    "GetVersion",
    "Heartbeat",
    "InputMode",
    "Payload",
    "ProcedureResult",
    "RejectReason",
    "Rejection",
    "Request",
    "SetAxisState",
    "SetControllerMode",
    "SetInputVel",
    "Side",
    "arbitration_id",
    "check_node_id",
    "load_database",
    "split_arbitration_id",
]

#: Bits of the 11-bit id taken by the command id; the node id sits above them.
NODE_ID_BITS = 5
#: Largest node id that fits an 11-bit id.
MAX_NODE_ID = 0x3F
#: Node id of an unaddressed ODrive (0.6 docs, "Discovery & Addressing"): no configured axis
#: may use it, and frames carrying it are addressed to no axis.
UNADDRESSED_NODE_ID = 0x3F

DBC_PATH = resources.files(__package__).joinpath("odrive_cansimple.dbc")


class AxisState(enum.IntEnum):
    """``ODrive.Axis.AxisState`` (``odrive`` 0.6.11 ``enums.py``; 5 from the 0.6.10 DBC)."""

    UNDEFINED = 0
    IDLE = 1
    STARTUP_SEQUENCE = 2
    FULL_CALIBRATION_SEQUENCE = 3
    MOTOR_CALIBRATION = 4
    SENSORLESS_CONTROL = 5
    ENCODER_INDEX_SEARCH = 6
    ENCODER_OFFSET_CALIBRATION = 7
    CLOSED_LOOP_CONTROL = 8
    LOCKIN_SPIN = 9
    ENCODER_DIR_FIND = 10
    HOMING = 11
    ENCODER_HALL_POLARITY_CALIBRATION = 12
    ENCODER_HALL_PHASE_CALIBRATION = 13
    ANTICOGGING_CALIBRATION = 14
    HARMONIC_CALIBRATION = 15
    HARMONIC_CALIBRATION_COMMUTATION = 16


class ControlMode(enum.IntEnum):
    """``ODrive.Controller.ControlMode``."""

    VOLTAGE_CONTROL = 0
    TORQUE_CONTROL = 1
    VELOCITY_CONTROL = 2
    POSITION_CONTROL = 3


class InputMode(enum.IntEnum):
    """``ODrive.Controller.InputMode``."""

    INACTIVE = 0
    PASSTHROUGH = 1
    VEL_RAMP = 2
    POS_FILTER = 3
    MIX_CHANNELS = 4
    TRAP_TRAJ = 5
    TORQUE_RAMP = 6
    MIRROR = 7
    TUNING = 8


class AxisError(enum.IntFlag):
    """``ODrive.Error`` bits (``odrive`` 0.6.11 ``ODriveError``), as in Active_Errors / Disarm_Reason.

    Heartbeat's Axis_Error is ``active_errors | disarm_reason`` (0.6.10 DBC).
    """

    NONE = 0
    INITIALIZING = 0x1
    SYSTEM_LEVEL = 0x2
    TIMING_ERROR = 0x4
    MISSING_ESTIMATE = 0x8
    BAD_CONFIG = 0x10
    DRV_FAULT = 0x20
    MISSING_INPUT = 0x40
    DC_BUS_OVER_VOLTAGE = 0x100
    DC_BUS_UNDER_VOLTAGE = 0x200
    DC_BUS_OVER_CURRENT = 0x400
    DC_BUS_OVER_REGEN_CURRENT = 0x800
    CURRENT_LIMIT_VIOLATION = 0x1000
    MOTOR_OVER_TEMP = 0x2000
    INVERTER_OVER_TEMP = 0x4000
    VELOCITY_LIMIT_VIOLATION = 0x8000
    POSITION_LIMIT_VIOLATION = 0x10000
    REQUESTED_CURRENT_TOO_HIGH = 0x20000
    WATCHDOG_TIMER_EXPIRED = 0x1000000
    ESTOP_REQUESTED = 0x2000000
    SPINOUT_DETECTED = 0x4000000
    BRAKE_RESISTOR_DISARMED = 0x8000000
    THERMISTOR_DISCONNECTED = 0x10000000
    CALIBRATION_ERROR = 0x40000000


class ProcedureResult(enum.IntEnum):
    """``ODrive.ProcedureResult`` (Heartbeat byte 5)."""

    SUCCESS = 0
    BUSY = 1
    CANCELLED = 2
    DISARMED = 3
    NO_RESPONSE = 4
    POLE_PAIR_CPR_MISMATCH = 5
    PHASE_RESISTANCE_OUT_OF_RANGE = 6
    PHASE_INDUCTANCE_OUT_OF_RANGE = 7
    UNBALANCED_PHASES = 8
    INVALID_MOTOR_TYPE = 9
    ILLEGAL_HALL_STATE = 10
    TIMEOUT = 11
    HOMING_WITHOUT_ENDSTOP = 12
    INVALID_STATE = 13
    NOT_CALIBRATED = 14
    NOT_CONVERGING = 15
    REQUESTED_CURRENT_TOO_HIGH = 16


class Side(enum.StrEnum):
    """Which paddle wheel (project convention: node 0 left, node 1 right by default)."""

    LEFT = "left"
    RIGHT = "right"


class CmdId(enum.IntEnum):
    """CANSimple command ids used by this project (low 5 bits of the frame id)."""

    GET_VERSION = 0x00
    HEARTBEAT = 0x01
    ESTOP = 0x02
    GET_ERROR = 0x03
    SET_AXIS_STATE = 0x07
    GET_ENCODER_ESTIMATES = 0x09
    SET_CONTROLLER_MODE = 0x0B
    SET_INPUT_VEL = 0x0D
    GET_IQ = 0x14
    GET_BUS_VOLTAGE_CURRENT = 0x17
    CLEAR_ERRORS = 0x18


# --- typed messages -------------------------------------------------------------
# Each dataclass names its DBC message (DBC_NAME) and maps each field to a DBC
# signal (SIGNALS, field -> signal). Field types that are enums are converted.


@dataclass(frozen=True)
class FirmwareVersion:
    """Firmware version ``major.minor.revision`` of a drive."""

    major: int
    minor: int
    revision: int
    unreleased: bool = False

    def __str__(self) -> str:
        return f"{self.major}.{self.minor}.{self.revision}" + ("-dev" if self.unreleased else "")


@dataclass(frozen=True)
class GetVersion:
    """Drive -> master, reply to a request (firmware 0.6.x; 0.5.x does not answer)."""

    DBC_NAME: ClassVar[str] = "Get_Version"
    CMD_ID: ClassVar[CmdId] = CmdId.GET_VERSION
    SIGNALS: ClassVar[dict[str, str]] = {
        "protocol_version": "Protocol_Version",
        "hw_major": "Hw_Version_Major",
        "hw_minor": "Hw_Version_Minor",
        "hw_variant": "Hw_Version_Variant",
        "fw_major": "Fw_Version_Major",
        "fw_minor": "Fw_Version_Minor",
        "fw_revision": "Fw_Version_Revision",
        "fw_unreleased": "Fw_Version_Unreleased",
    }

    protocol_version: int
    """Always 2 on firmware 0.6.x (0.6.10 DBC)."""
    hw_major: int
    hw_minor: int
    hw_variant: int
    fw_major: int
    fw_minor: int
    fw_revision: int
    fw_unreleased: int = 0

    @property
    def firmware(self) -> FirmwareVersion:
        return FirmwareVersion(self.fw_major, self.fw_minor, self.fw_revision, bool(self.fw_unreleased))


@dataclass(frozen=True)
class GetIq:
    """Drive -> master, reply to a request: FOC q-axis current, A."""

    DBC_NAME: ClassVar[str] = "Get_Iq"
    CMD_ID: ClassVar[CmdId] = CmdId.GET_IQ
    SIGNALS: ClassVar[dict[str, str]] = {"iq_setpoint_a": "Iq_Setpoint", "iq_measured_a": "Iq_Measured"}

    iq_setpoint_a: float
    iq_measured_a: float


@dataclass(frozen=True)
class BusVoltageCurrent:
    """Drive -> master, reply to a request: DC bus voltage (V) and current (A)."""

    DBC_NAME: ClassVar[str] = "Get_Bus_Voltage_Current"
    CMD_ID: ClassVar[CmdId] = CmdId.GET_BUS_VOLTAGE_CURRENT
    SIGNALS: ClassVar[dict[str, str]] = {"bus_voltage_v": "Bus_Voltage", "bus_current_a": "Bus_Current"}

    bus_voltage_v: float
    bus_current_a: float


@dataclass(frozen=True)
class Heartbeat:
    """Drive -> master, cyclic (100 ms default)."""

    DBC_NAME: ClassVar[str] = "Heartbeat"
    CMD_ID: ClassVar[CmdId] = CmdId.HEARTBEAT
    SIGNALS: ClassVar[dict[str, str]] = {
        "axis_error": "Axis_Error",
        "axis_state": "Axis_State",
        "procedure_result": "Procedure_Result",
        "trajectory_done": "Trajectory_Done_Flag",
    }

    axis_error: int
    """``active_errors | disarm_reason`` bits, see :class:`AxisError`."""
    axis_state: AxisState
    procedure_result: int = ProcedureResult.SUCCESS
    trajectory_done: bool = False


@dataclass(frozen=True)
class Estop:
    """Master -> drive: disarm now, sets ESTOP_REQUESTED."""

    DBC_NAME: ClassVar[str] = "Estop"
    CMD_ID: ClassVar[CmdId] = CmdId.ESTOP
    SIGNALS: ClassVar[dict[str, str]] = {}


@dataclass(frozen=True)
class GetError:
    """Drive -> master, reply to an RTR Get_Error."""

    DBC_NAME: ClassVar[str] = "Get_Error"
    CMD_ID: ClassVar[CmdId] = CmdId.GET_ERROR
    SIGNALS: ClassVar[dict[str, str]] = {
        "active_errors": "Active_Errors",
        "disarm_reason": "Disarm_Reason",
    }

    active_errors: int
    """Active error bits, see :class:`AxisError`."""
    disarm_reason: int
    """Error bits that caused the last disarm, see :class:`AxisError`."""


@dataclass(frozen=True)
class SetAxisState:
    """Master -> drive: request an axis state."""

    DBC_NAME: ClassVar[str] = "Set_Axis_State"
    CMD_ID: ClassVar[CmdId] = CmdId.SET_AXIS_STATE
    SIGNALS: ClassVar[dict[str, str]] = {"requested_state": "Axis_Requested_State"}

    requested_state: AxisState


@dataclass(frozen=True)
class EncoderEstimates:
    """Drive -> master, cyclic (10 ms default). Motor side, not wheel side."""

    DBC_NAME: ClassVar[str] = "Get_Encoder_Estimates"
    CMD_ID: ClassVar[CmdId] = CmdId.GET_ENCODER_ESTIMATES
    SIGNALS: ClassVar[dict[str, str]] = {"pos_rev": "Pos_Estimate", "vel_rev_s": "Vel_Estimate"}

    pos_rev: float
    """Motor position, rev."""
    vel_rev_s: float
    """Motor velocity, rev/s."""


@dataclass(frozen=True)
class SetControllerMode:
    """Master -> drive: control mode and input mode."""

    DBC_NAME: ClassVar[str] = "Set_Controller_Mode"
    CMD_ID: ClassVar[CmdId] = CmdId.SET_CONTROLLER_MODE
    SIGNALS: ClassVar[dict[str, str]] = {"control_mode": "Control_Mode", "input_mode": "Input_Mode"}

    control_mode: ControlMode
    input_mode: InputMode


@dataclass(frozen=True)
class SetInputVel:
    """Master -> drive: motor velocity set-point (the drive keeps it in every state)."""

    DBC_NAME: ClassVar[str] = "Set_Input_Vel"
    CMD_ID: ClassVar[CmdId] = CmdId.SET_INPUT_VEL
    SIGNALS: ClassVar[dict[str, str]] = {"vel_rev_s": "Input_Vel", "torque_ff_nm": "Input_Torque_FF"}

    vel_rev_s: float
    """Motor velocity set-point, rev/s."""
    torque_ff_nm: float = 0.0
    """Torque feed-forward, N·m."""


@dataclass(frozen=True)
class ClearErrors:
    """Master -> drive: clear active errors."""

    DBC_NAME: ClassVar[str] = "Clear_Errors"
    CMD_ID: ClassVar[CmdId] = CmdId.CLEAR_ERRORS
    SIGNALS: ClassVar[dict[str, str]] = {"identify": "Identify"}
    MIN_LENGTH: ClassVar[int] = 0
    """Firmware before 0.6.9 sends Clear_Errors with no data: Identify is optional."""

    identify: bool = False


@dataclass(frozen=True)
class Request:
    """An RTR frame asking the drive to send message ``cmd_id`` now."""

    cmd_id: CmdId


Payload = (
    GetVersion
    | Heartbeat
    | Estop
    | GetError
    | SetAxisState
    | EncoderEstimates
    | SetControllerMode
    | SetInputVel
    | ClearErrors
    | GetIq
    | BusVoltageCurrent
)
_PAYLOAD_TYPES: tuple[Any, ...] = (
    GetVersion,
    Heartbeat,
    Estop,
    GetError,
    SetAxisState,
    EncoderEstimates,
    SetControllerMode,
    SetInputVel,
    ClearErrors,
    GetIq,
    BusVoltageCurrent,
)
_TYPE_BY_CMD: dict[int, Any] = {t.CMD_ID: t for t in _PAYLOAD_TYPES}
_FIELD_TYPES: dict[type, dict[str, type]] = {}


@dataclass(frozen=True)
class Frame:
    """A decoded frame: the node it came from / goes to and its content."""

    node_id: int
    payload: Payload | Request


class RejectReason(enum.StrEnum):
    """Why a received frame was dropped. Values are the counter keys."""

    UNKNOWN_ID = "unknown_id"
    """Extended id, or a command id that is not in the DBC."""
    WRONG_LENGTH = "wrong_length"
    """Too short for the DBC layout (or longer than 8 bytes)."""
    NON_FINITE = "non_finite"
    """A float signal is NaN or infinite."""
    OUT_OF_RANGE = "out_of_range"
    """A signal is outside its DBC [min|max] or not a known enum value."""
    ERROR_FRAME = "error_frame"
    """A CAN error frame."""


@dataclass(frozen=True)
class Rejection:
    """A frame that was not accepted, with the reason and a human-readable detail."""

    reason: RejectReason
    detail: str
    arbitration_id: int


@dataclass
class CanFrameCounters:
    """Frame counters of one bus endpoint (driver or emulated pair)."""

    rx: int = 0
    """Frames received (all, including rejected and ignored)."""
    tx: int = 0
    """Frames sent."""
    rejected: Counter[str] = field(default_factory=Counter)
    """Received frames dropped by the codec, by :class:`RejectReason` value."""
    ignored: int = 0
    """Well-formed frames not for this endpoint (other nodes, other direction)."""
    rx_errors: int = 0
    """Exceptions raised by ``bus.recv``."""
    tx_errors: int = 0
    """Exceptions raised by ``bus.send``."""

    def as_dict(self) -> dict[str, int]:
        """Flat ``{name: count}``; rejections as ``rejected_<reason>``."""
        flat = {
            "rx": self.rx,
            "tx": self.tx,
            "ignored": self.ignored,
            "rx_errors": self.rx_errors,
            "tx_errors": self.tx_errors,
        }
        flat.update({f"rejected_{reason}": n for reason, n in sorted(self.rejected.items())})
        return flat


def arbitration_id(node_id: int, cmd_id: int) -> int:
    """11-bit CANSimple id: ``node_id << 5 | cmd_id``. Raises ValueError if out of range."""
    if not 0 <= node_id <= MAX_NODE_ID:
        raise ValueError(f"node id {node_id} outside 0..{MAX_NODE_ID}")
    if not 0 <= cmd_id < (1 << NODE_ID_BITS):
        raise ValueError(f"command id {cmd_id} outside 0..31")
    return (node_id << NODE_ID_BITS) | cmd_id


def check_node_id(node_id: int, what: str = "node id") -> int:
    """Return ``node_id`` if a drive may be configured with it (0..0x3E), else raise ValueError."""
    if isinstance(node_id, bool) or not isinstance(node_id, int) or not 0 <= node_id < UNADDRESSED_NODE_ID:
        raise ValueError(
            f"{what} {node_id!r} outside 0..{UNADDRESSED_NODE_ID - 1} "
            f"({UNADDRESSED_NODE_ID:#x} is the unaddressed node id of ODrive 0.6)"
        )
    return node_id


def split_arbitration_id(arb_id: int) -> tuple[int, int]:
    """Inverse of :func:`arbitration_id`: ``(node_id, cmd_id)``."""
    return arb_id >> NODE_ID_BITS, arb_id & ((1 << NODE_ID_BITS) - 1)


@functools.cache
def load_database(path: str | None = None) -> Database:
    """Load the CANSimple DBC (the packaged one by default). Cached."""
    with resources.as_file(DBC_PATH) as default_path:
        database = cantools.database.load_file(str(path or default_path), strict=True)
    if not isinstance(database, Database):
        raise ValueError(f"{path or default_path} is not a CAN database")
    return database


def _field_types(cls: type[Payload]) -> dict[str, type]:
    """Map field name -> enum class (or bool/int/float) from the dataclass annotations."""
    cached = _FIELD_TYPES.get(cls)
    if cached is None:
        names = {
            "AxisState": AxisState,
            "ControlMode": ControlMode,
            "InputMode": InputMode,
            "int": int,
            "float": float,
            "bool": bool,
        }
        cached = {f.name: names[str(f.type)] for f in fields(cls)}
        _FIELD_TYPES[cls] = cached
    return cached


def _min_length_bytes(dbc_msg: DbcMessage) -> int:
    """Bytes needed to hold every signal of the message (0 for no signals)."""
    return max((math.ceil((s.start + s.length) / 8) for s in dbc_msg.signals), default=0)


class CanSimpleCodec:
    """Encode typed messages to :class:`can.Message` and decode them back.

    :param database: a cantools database with the CANSimple layouts (node 0 ids);
        the packaged DBC by default.
    """

    def __init__(self, database: Database | None = None) -> None:
        self.database = database if database is not None else load_database()
        self._dbc_by_cmd: dict[int, DbcMessage] = {}
        for cls in _PAYLOAD_TYPES:
            dbc_msg = self.database.get_message_by_name(cls.DBC_NAME)
            if dbc_msg.frame_id != cls.CMD_ID:
                raise ValueError(
                    f"DBC message {cls.DBC_NAME} has id {dbc_msg.frame_id:#x}, expected {int(cls.CMD_ID):#x}"
                )
            self._dbc_by_cmd[cls.CMD_ID] = dbc_msg
        self._drive_sent = {
            cmd for cmd, m in self._dbc_by_cmd.items() if list(m.senders or ()) == ["ODrive_Axis"]
        }
        """Commands the drive sends: an empty data frame for one of them is a request."""
        self._min_length = {
            cmd: getattr(_TYPE_BY_CMD[cmd], "MIN_LENGTH", _min_length_bytes(m))
            for cmd, m in self._dbc_by_cmd.items()
        }
        self._checks = {
            cmd: tuple((sig.name, sig.minimum, sig.maximum) for sig in m.signals)
            for cmd, m in self._dbc_by_cmd.items()
        }
        """Per command: (signal, minimum, maximum) of each DBC signal, in DBC order."""
        self._fields = {
            cmd: tuple(
                (name, _TYPE_BY_CMD[cmd].SIGNALS[name], kind)
                for name, kind in _field_types(_TYPE_BY_CMD[cmd]).items()
            )
            for cmd in self._dbc_by_cmd
        }
        """Per command: (field, signal, type) of each payload field."""
        self._fast: dict[int, Any] = {}
        """Per command: its :class:`~can_paddles.fastpack.FastFrame` (derived from the same DBC
        message, tested bit for bit against cantools), for the messages whose payload names
        every signal; the others go through cantools."""
        from .fastpack import FastFrame  # fastpack imports this module

        for cmd, m in self._dbc_by_cmd.items():
            if not m.signals or set(_TYPE_BY_CMD[cmd].SIGNALS.values()) != {sig.name for sig in m.signals}:
                continue
            if any(sig.length > 32 for sig in m.signals):
                continue  # FastFrame takes floats: wider integers stay with cantools
            try:
                self._fast[cmd] = FastFrame(m)
            except ValueError:
                continue

    # --- encode -----------------------------------------------------------------

    def encode(self, node_id: int, payload: Payload) -> can.Message:
        """Encode ``payload`` for ``node_id``.

        Raises ValueError for a non-finite float and cantools' EncodeError for a
        value outside the DBC range: bad numbers never make it onto the bus.
        """
        dbc_msg = self._dbc_by_cmd[type(payload).CMD_ID]
        signals: dict[str, float | int] = {}
        for field_name, signal_name in type(payload).SIGNALS.items():
            value = getattr(payload, field_name)
            if not isinstance(value, (bool, enum.IntEnum)) and not math.isfinite(float(value)):
                raise ValueError(f"{type(payload).__name__}.{field_name} is not finite: {value!r}")
            if isinstance(value, enum.Enum):
                value = int(value.value)
            signals[signal_name] = int(value) if isinstance(value, bool) else value
        fast = self._fast.get(dbc_msg.frame_id)
        if fast is not None:
            data = fast.encode(*(signals[name] for name in fast.signal_names))
        else:
            data = dbc_msg.encode(signals, strict=True)
        return can.Message(
            arbitration_id=arbitration_id(node_id, dbc_msg.frame_id),
            is_extended_id=False,
            data=data,
        )

    def encode_request(self, node_id: int, cmd_id: CmdId) -> can.Message:
        """An RTR frame asking ``node_id`` for message ``cmd_id`` (DLC = DBC length)."""
        dbc_msg = self._dbc_by_cmd[cmd_id]
        return can.Message(
            arbitration_id=arbitration_id(node_id, dbc_msg.frame_id),
            is_extended_id=False,
            is_remote_frame=True,
            dlc=dbc_msg.length,
        )

    # --- decode -----------------------------------------------------------------

    def decode(self, msg: can.Message) -> Frame | Rejection:
        """Decode a received frame; never raises for bad frame content."""
        arb_id = msg.arbitration_id
        if msg.is_error_frame:
            return Rejection(RejectReason.ERROR_FRAME, "error frame", arb_id)
        if msg.is_extended_id or not 0 <= arb_id < (1 << 11):
            return Rejection(RejectReason.UNKNOWN_ID, f"not an 11-bit CANSimple id: {arb_id:#x}", arb_id)
        node_id, cmd_id = split_arbitration_id(arb_id)
        dbc_msg = self._dbc_by_cmd.get(cmd_id)
        if dbc_msg is None:
            return Rejection(RejectReason.UNKNOWN_ID, f"command id {cmd_id:#04x} not in the DBC", arb_id)
        if msg.is_remote_frame:
            return Frame(node_id, Request(CmdId(cmd_id)))
        data = bytes(msg.data)
        if not data and cmd_id in self._drive_sent:
            return Frame(node_id, Request(CmdId(cmd_id)))
        if not self._min_length[cmd_id] <= len(data) <= 8:
            return Rejection(
                RejectReason.WRONG_LENGTH,
                f"{dbc_msg.name}: {len(data)} bytes, need {self._min_length[cmd_id]}..8",
                arb_id,
            )
        fast = self._fast.get(cmd_id)
        try:
            if fast is not None and fast.min_length <= len(data) <= fast.length:
                signals = dict(zip(fast.signal_names, fast.decode(data), strict=True))
            else:
                signals = cast(
                    dict[str, Any],
                    dbc_msg.decode(data, decode_choices=False, scaling=True, allow_truncated=True),
                )
        except (cantools.database.DecodeError, ValueError) as exc:  # pragma: no cover - defensive
            return Rejection(RejectReason.WRONG_LENGTH, f"{dbc_msg.name}: {exc}", arb_id)
        if not isinstance(signals, dict):  # pragma: no cover - the DBC has no multiplexed messages
            return Rejection(RejectReason.WRONG_LENGTH, f"{dbc_msg.name}: not a flat signal set", arb_id)
        numbers: dict[str, int | float] = {}
        for name, minimum, maximum in self._checks[cmd_id]:
            if name not in signals:  # optional trailing signal (see MIN_LENGTH)
                continue
            value = signals[name]
            if not isinstance(value, (int, float)):  # pragma: no cover - decoded without choices
                return Rejection(RejectReason.OUT_OF_RANGE, f"{name} = {value!r} not a number", arb_id)
            if isinstance(value, float) and not math.isfinite(value):
                return Rejection(RejectReason.NON_FINITE, f"{name} = {value!r}", arb_id)
            if (minimum is not None and value < minimum) or (maximum is not None and value > maximum):
                return Rejection(
                    RejectReason.OUT_OF_RANGE,
                    f"{name} = {value!r} outside [{minimum}, {maximum}]",
                    arb_id,
                )
            numbers[name] = value
        kwargs: dict[str, Any] = {}
        for field_name, signal_name, kind in self._fields[cmd_id]:
            if signal_name not in numbers:
                continue  # dataclass default
            raw = numbers[signal_name]
            try:
                kwargs[field_name] = kind(raw) if kind is not float else float(raw)
            except ValueError:
                return Rejection(
                    RejectReason.OUT_OF_RANGE,
                    f"{signal_name} = {raw!r} not a {kind.__name__}",
                    arb_id,
                )
        return Frame(node_id, _TYPE_BY_CMD[cmd_id](**kwargs))
