"""The requests of the bus: one declaration per query payload, and their decoders.

Every queryable (docs/bus.md) takes a JSON payload declared here: a command of the
server (a tagged union on "command"), a parameter set, a recorder command, a replay
control. A payload is decoded once against its declaration; anything that is not one,
however malformed (binary, invalid UTF-8, deeply nested, too large, the wrong type, an
unknown or extra field), raises `RequestError` naming each problem by field, so every
request gets an answer that says what was wrong. Limits (ranges, known names) are the
answering side's: these types say only what shape a request has.
Dataflow position: between a client's query and the handler that answers it.
"""

from __future__ import annotations

import re
from typing import Annotated, Any, TypeVar, get_args

import msgspec

MAX_REQUEST_BYTES = 65_536
"""The largest payload a request may have; a bigger one is refused unread."""
NOTES_MAX_CHARS = 10_000
"""The operator's notes of a recorder session, at most."""


class RequestError(ValueError):
    """A payload that is not the request it should be; `problems` maps each field (or
    `payload`, for the whole) to why. The message reads `payload is not valid JSON (...)`,
    `speed: must be a number, got str`, or as `message` says."""

    def __init__(self, problems: dict[str, str], message: str = "") -> None:
        super().__init__(message or "; ".join(_sentence(k, v) for k, v in problems.items()))
        self.problems = problems


def _sentence(name: str, why: str) -> str:
    return f"payload {why}" if name == "payload" else f"{name}: {why}"


class _Request(msgspec.Struct, frozen=True, kw_only=True, forbid_unknown_fields=True):
    """A request names every field it takes; any other is an error."""


# the server's commands: biartic/<rig>/command -------------------------------------------


class _Command(_Request, frozen=True, tag_field="command"):
    pass


class StartCommand(_Command, frozen=True, tag="start"):
    """idle -> running."""


class StopCommand(_Command, frozen=True, tag="stop"):
    """running -> stopping: the currents fade out, then idle."""


class EstopCommand(_Command, frozen=True, tag="estop"):
    """Zero current now, latched until reset; the only command a wildcard key may carry."""


class ResetCommand(_Command, frozen=True, tag="reset"):
    """estop or fault -> idle."""


class MarkerCommand(_Command, frozen=True, tag="marker"):
    """A `marker` event with this text (`marker` when empty)."""

    text: str = ""


class CalibrateCommand(_Command, frozen=True, tag="calibrate"):
    """Idle only: zero the readings over the next ticks, with the cable slack, the shank
    still and the foot in the reference pose; the result comes as events."""


class InjectCommand(_Command, frozen=True, tag="inject"):
    """A simulated fault at the hardware boundary (the simulated rig only); `none` ends it."""

    fault: str


class ExperimentCommand(_Command, frozen=True, tag="experiment"):
    """Idle only: run an identification experiment (contract/experiments.py) with its
    amplitude (A of the largest current step, or N of the cable's peak force; the
    experiment's default when absent). It ends by itself, by stop or by E-STOP."""

    name: str
    amplitude: float | None = None


class ConfirmCommand(_Command, frozen=True, tag="confirm"):
    """The operator has taken the pose the running experiment asks for (hardware)."""


class HomeCommand(_Command, frozen=True, tag="home"):
    """Idle only, the test robot: find the stages' zero on their limit switches; `start`
    is refused until it has."""


CommandRequest = (
    StartCommand
    | StopCommand
    | EstopCommand
    | ResetCommand
    | MarkerCommand
    | CalibrateCommand
    | InjectCommand
    | ExperimentCommand
    | ConfirmCommand
    | HomeCommand
)


def command_name(request: CommandRequest) -> str:
    """The `command` of a decoded command: its tag."""
    return str(request.__struct_config__.tag)


# parameters: biartic/<rig>/params ---------------------------------------------------------

ParamsRequest = dict[str, float]
"""A parameter set: names to numbers, e.g. {"kappa": 0.4}; ranges are the server's."""


# the recorder: biartic/<rig>/recorder -----------------------------------------------------


class _RecorderCommand(_Request, frozen=True, tag_field="command"):
    pass


class RecordRequest(_RecorderCommand, frozen=True, tag="record"):
    """Record sessions (on) or stop recording now (off)."""

    on: bool


class NotesRequest(_RecorderCommand, frozen=True, tag="notes"):
    """The operator's notes of the session, replacing the previous ones."""

    text: Annotated[str, msgspec.Meta(max_length=NOTES_MAX_CHARS)]


RecorderRequest = RecordRequest | NotesRequest


# a replay's controls: biartic/<rig>/replay ------------------------------------------------


class _ReplayCommand(_Request, frozen=True, tag_field="command"):
    pass


class PlayControl(_ReplayCommand, frozen=True, tag="play"):
    """Play from the playhead (from the start again at the end of the file)."""


class PauseControl(_ReplayCommand, frozen=True, tag="pause"):
    pass


class SpeedControl(_ReplayCommand, frozen=True, tag="speed"):
    speed: float
    """Times real time; the replay's range."""


class SeekControl(_ReplayCommand, frozen=True, tag="seek"):
    t_s: float
    """On the recording's own time axis."""


class PositionControl(_ReplayCommand, frozen=True, tag="position"):
    """Nothing: where the replay stands (also the answer to an empty payload)."""


ReplayControl = PlayControl | PauseControl | SpeedControl | SeekControl | PositionControl

REQUESTS: dict[str, Any] = {
    "CommandRequest": CommandRequest,
    "ParamsRequest": ParamsRequest,
    "RecorderRequest": RecorderRequest,
    "ReplayControl": ReplayControl,
}
"""Every request type by name, for `biartic schema`."""


# decoding ---------------------------------------------------------------------------------

T = TypeVar("T")

_COMMANDS: msgspec.json.Decoder[CommandRequest] = msgspec.json.Decoder(CommandRequest)
_RECORDER: msgspec.json.Decoder[RecorderRequest] = msgspec.json.Decoder(RecorderRequest)
_REPLAY: msgspec.json.Decoder[ReplayControl] = msgspec.json.Decoder(ReplayControl)
_PARAMS_OBJECT = msgspec.json.Decoder(dict[str, msgspec.Raw])
_NUMBER = msgspec.json.Decoder(float)


def decode_command(payload: bytes | None) -> CommandRequest:
    """A command of the server, or RequestError."""
    return _decode_tagged(payload, _COMMANDS, CommandRequest)


def decode_recorder_request(payload: bytes | None) -> RecorderRequest:
    """A recorder command, or RequestError."""
    return _decode_tagged(payload, _RECORDER, RecorderRequest)


def decode_replay_control(payload: bytes | None) -> ReplayControl:
    """A replay control; an empty payload asks for the position."""
    if not payload:
        return PositionControl()
    return _decode_tagged(payload, _REPLAY, ReplayControl)


def decode_params(payload: bytes) -> ParamsRequest:
    """A parameter set, or RequestError naming every value that is not a number.

    The object is decoded first with its values kept as raw JSON, then each value, so
    that one reply names every bad field, not only the first.
    """
    values = _decode(payload, _PARAMS_OBJECT, _PARAMS_SHAPE)
    numbers: ParamsRequest = {}
    problems: dict[str, str] = {}
    for name, raw in values.items():
        try:
            numbers[name] = _NUMBER.decode(raw)
        except msgspec.ValidationError as error:
            problems[name] = _number_problem(str(error), bytes(raw))
    if problems:
        raise RequestError(problems)
    return numbers


_PARAMS_SHAPE = "must be a JSON object of parameter names to numbers"


def _decode_tagged(payload: bytes | None, decoder: msgspec.json.Decoder[T], union: object) -> T:
    kinds = get_args(union)
    tag_field = str(kinds[0].__struct_config__.tag_field)
    tags = ", ".join(str(kind.__struct_config__.tag) for kind in kinds)
    shape = f'must be {{"{tag_field}": "<name>", ...}} ({tags})'
    if not payload:
        raise RequestError({"payload": f"is empty; it {shape}"})
    try:
        return _decode(payload, decoder, shape)
    except RequestError as error:
        if tag_field in error.problems and error.problems[tag_field].startswith("invalid value"):
            value = error.problems[tag_field].removeprefix("invalid value ")
            why = f"unknown {tag_field} {value} ({tags})"
            raise RequestError({tag_field: why}, message=why) from None
        if error.problems.get(tag_field) == "missing":
            raise RequestError({"payload": shape}) from None
        extra = [name for name, why in error.problems.items() if why == "is not a field"]
        if extra:
            kind = _kind_of(payload, tag_field, kinds)
            fields = ", ".join(kind.__struct_fields__) if kind else ""
            takes = f"takes {fields}" if fields else "takes no other field"
            why = f"is not a field of {kind.__struct_config__.tag} ({takes})" if kind else ""
            raise RequestError({extra[0]: why or "is not a field"}) from None
        raise


def _kind_of(payload: bytes, tag_field: str, kinds: tuple[Any, ...]) -> Any:
    """The declaration a payload's tag names (it decoded as far as its fields)."""
    try:
        tag = msgspec.json.decode(_PARAMS_OBJECT.decode(payload)[tag_field])
    except (msgspec.DecodeError, msgspec.ValidationError, KeyError, RecursionError):
        return None
    return next((kind for kind in kinds if kind.__struct_config__.tag == tag), None)


def _decode(payload: bytes, decoder: msgspec.json.Decoder[T], shape: str) -> T:
    if len(payload) > MAX_REQUEST_BYTES:
        why = f"is {len(payload)} bytes; a request has at most {MAX_REQUEST_BYTES}"
        raise RequestError({"payload": why})
    try:
        return decoder.decode(payload)
    except msgspec.ValidationError as error:
        raise RequestError(_validation_problems(str(error), shape)) from None
    except msgspec.DecodeError as error:
        raise RequestError(_decode_problems(payload, str(error))) from None
    except UnicodeDecodeError as error:
        raise RequestError({"payload": f"is not valid UTF-8 ({error.reason})"}) from None
    except RecursionError:
        raise RequestError({"payload": "is nested too deeply"}) from None


_AT = re.compile(r"^(?P<what>.*?)(?: - at `\$(?P<path>.*)`)?$", re.DOTALL)
_FIELD_IN = re.compile(
    r"^Object (?P<how>missing required|contains unknown) field `(?P<name>.*)`$", re.DOTALL
)
_EXPECTED = re.compile(r"^Expected `(?P<want>[^`]*)`(?:, got `(?P<got>[^`]*)`)?$")
_LONGEST = re.compile(r"^Expected `str` of length <= (?P<n>\d+)$")
_WANTED = {
    "float": "a number",
    "int": "an integer",
    "str": "a string",
    "bool": "true or false",
    "object": "a JSON object",
    "array": "a JSON array",
}
_ECHO_CHARS = 64
"""What is quoted of a client's own text (a name, a value) in an error."""


def _validation_problems(message: str, shape: str) -> dict[str, str]:
    """msgspec's "Expected `float`, got `str` - at `$.speed`" as {"speed": "must be ..."}."""
    match = _AT.match(message)
    what, path = (match["what"], match["path"] or "") if match else (message, "")
    field = _short(path.removeprefix("."))
    found = _FIELD_IN.match(what)
    if found:
        name = _short(f"{field}.{found['name']}" if field else found["name"])
        return {name: "missing" if found["how"] == "missing required" else "is not a field"}
    if not field:
        return {"payload": shape if _EXPECTED.match(what) else what[:1].lower() + what[1:]}
    return {field: _field_problem(what)}


def _field_problem(what: str) -> str:
    longest = _LONGEST.match(what)
    if longest:
        return f"must be a string of at most {longest['n']} characters"
    expected = _EXPECTED.match(what)
    if expected:
        want = _WANTED.get(expected["want"], expected["want"])
        return f"must be {want}" + (f", got {expected['got']}" if expected["got"] else "")
    if what == "Number out of range":
        return "must be finite (a number out of range)"
    if what.startswith("Invalid value "):
        return "invalid value " + _short(what.removeprefix("Invalid value "))
    return what[:1].lower() + what[1:]


def _number_problem(message: str, raw: bytes) -> str:
    expected = _EXPECTED.match(message)
    if expected and expected["got"]:
        return f"must be a number, got {expected['got']}"
    return f"must be finite, got {_short(raw.decode(errors='replace'))}"


_MALFORMED_AT = re.compile(r"\(byte (?P<at>\d+)\)")
_KEY_BEFORE = re.compile(rb'"(?P<key>(?:[^"\\]|\\.)*)"\s*:\s*-?$', re.DOTALL)
_NOT_FINITE = {b"NaN": "nan", b"Infinity": "inf"}


def _decode_problems(payload: bytes, message: str) -> dict[str, str]:
    """Not JSON; JSON has no NaN or Infinity, so a value that is one is named by its key."""
    found = _MALFORMED_AT.search(message)
    at = int(found["at"]) if found else -1
    for token, word in _NOT_FINITE.items():
        if at >= 0 and payload.startswith(token, at):
            sign = "-" if payload[at - 1 : at] == b"-" else ""
            key = _KEY_BEFORE.search(payload, 0, at)
            name = _json_string(key["key"]) if key else None
            if name is not None:
                return {_short(name): f"must be finite, got {sign}{word}"}
            return {"payload": f"is not valid JSON ({sign}{token.decode()} at byte {at}: JSON "
                    "numbers are finite)"}  # fmt: skip
    return {"payload": f"is not valid JSON ({message.removeprefix('JSON is malformed: ')})"}


def _json_string(body: bytes) -> str | None:
    try:
        return msgspec.json.decode(b'"' + body + b'"', type=str)
    except (msgspec.DecodeError, msgspec.ValidationError, UnicodeDecodeError):
        return None


def _short(text: str) -> str:
    return text if len(text) <= _ECHO_CHARS else text[: _ECHO_CHARS - 3] + "..."
