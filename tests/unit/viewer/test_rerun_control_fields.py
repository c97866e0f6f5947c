"""The Viewer Control fields web/rerun/control.js writes and reads are those of the installed
rerun wheel: its `rerun` binary carries the protobuf descriptors of the API (the gRPC reflection
data), read here with a few lines of wire format, so a Rerun that renumbers a field fails this
test by name instead of leaving the page's time cursor silently dead.
"""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import pytest

from viewer.rerun_web import rerun_executable

ROOT = Path(__file__).resolve().parents[3]
# (proto file, message) -> {field: number}, as web/rerun/control.js and its node test use them
USED = {
    ("viewer_control", "ViewerControlRequest"): {"close": 1, "open": 4, "set_time_cursor": 6},
    ("viewer_control", "SetTimeCursorRequest"): {"timeline": 2, "time": 3, "play_state": 5},
    ("viewer_control", "CloseRequest"): {"all": 2},
    ("viewer_control", "OpenRequest"): {"url": 1},
    ("viewer_control", "GetStateResponse"): {"active_store_id": 2, "recordings": 3},
    ("viewer_control", "ViewerRecording"): {"store_id": 1, "current_time": 3, "play_state": 5},
    ("viewer_control", "TimeCursor"): {"timeline": 1, "time": 3},
    ("common", "Timeline"): {"name": 1},
    ("common", "TimelineTime"): {"time": 1},
}
PLAY_STATE = {"PLAY_STATE_PAUSED": 1, "PLAY_STATE_PLAYING": 2, "PLAY_STATE_FOLLOWING": 3}


def _varint(b: bytes, i: int) -> tuple[int, int]:
    out = shift = 0
    while True:
        c = b[i]
        i += 1
        out |= (c & 0x7F) << shift
        shift += 7
        if not c & 0x80:
            return out, i


def _fields(b: bytes) -> Iterator[tuple[int, int, object]]:
    """(field, wire type, value) of one message: ints for varints, bytes for the rest."""
    i = 0
    while i < len(b):
        key, i = _varint(b, i)
        field, wire = key >> 3, key & 7
        if wire == 0:
            value, i = _varint(b, i)
        elif wire == 2:
            n, i = _varint(b, i)
            value, i = b[i:i + n], i + n
        elif wire in (1, 5):
            n = 8 if wire == 1 else 4
            value, i = b[i:i + n], i + n
        else:
            raise ValueError(f"wire type {wire}")
        yield field, wire, value


def _file_descriptor(blob: bytes, name: str) -> bytes:
    """The serialized FileDescriptorProto named `name` inside the binary: it starts with its
    name (field 1) and runs while the tags are FileDescriptorProto's (fields 1..14)."""
    key = bytes([0x0A, len(name)]) + name.encode()
    start = blob.find(key)
    assert start >= 0, f"no descriptor of {name} in the rerun binary"
    i = start
    while i < len(blob):
        tag, j = _varint(blob, i)
        if not 1 <= tag >> 3 <= 14 or tag & 7 not in (0, 2):
            break
        if tag & 7 == 2:
            n, j = _varint(blob, j)
            j += n
        else:
            _, j = _varint(blob, j)
        i = j
    return blob[start:i]


def _messages(descriptor: bytes) -> tuple[dict[str, dict[str, int]], dict[str, dict[str, int]]]:
    """{message: {field: number}} and {enum: {value: number}} of a FileDescriptorProto."""
    def text(v: object) -> str:
        return bytes(v).decode()  # type: ignore[arg-type]

    messages, enums = {}, {}
    for field, _, value in _fields(descriptor):
        if field == 4:  # message_type: DescriptorProto { 1 name, 2 field }
            parts = list(_fields(value))  # type: ignore[arg-type]
            name = next(text(v) for f, _, v in parts if f == 1)
            numbers = {}
            for f, _, v in parts:
                if f == 2:  # FieldDescriptorProto { 1 name, 3 number }
                    got = {ff: vv for ff, _, vv in _fields(v)}  # type: ignore[arg-type]
                    numbers[text(got[1])] = int(got[3])  # type: ignore[arg-type]
            messages[name] = numbers
        elif field == 5:  # enum_type: EnumDescriptorProto { 1 name, 2 value { 1 name, 2 num } }
            parts = list(_fields(value))  # type: ignore[arg-type]
            name = next(text(v) for f, _, v in parts if f == 1)
            enums[name] = {text(d[1]): int(d[2]) for d in (
                {ff: vv for ff, _, vv in _fields(v)} for f, _, v in parts if f == 2)}
    return messages, enums


@pytest.fixture(scope="module")
def descriptors() -> dict[str, tuple[dict, dict]]:
    blob = Path(rerun_executable()).read_bytes()
    return {proto: _messages(_file_descriptor(blob, f"rerun/v1alpha1/{proto}.proto"))
            for proto in ("viewer_control", "common")}


@pytest.mark.parametrize(("where", "fields"), list(USED.items()), ids=lambda x: str(x))
def test_control_js_uses_the_wheels_field_numbers(descriptors: dict, where: tuple[str, str],
                                                  fields: dict[str, int]) -> None:
    proto, message = where
    declared = descriptors[proto][0].get(message)
    assert declared is not None, f"{message} is not in rerun's {proto}.proto any more"
    assert {k: declared.get(k) for k in fields} == fields, f"{message}: {declared}"


def test_play_states_and_the_numbers_in_control_js(descriptors: dict) -> None:
    play = descriptors["viewer_control"][1]["PlayState"]
    assert {k: play[k] for k in PLAY_STATE} == PLAY_STATE
    source = (ROOT / "web" / "rerun" / "control.js").read_text()
    for line in ("const CLOSE = 1;", "const OPEN = 4;", "const SET_TIME_CURSOR = 6;",
                 "export const PAUSED = 1;", "export const PLAYING = 2;",
                 "export const FOLLOWING = 3;"):
        assert line in source, line
