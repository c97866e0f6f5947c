"""The translations importers share: ranges, mode names, corrections, image encodings."""

from __future__ import annotations

import numpy as np
import pytest
from rosbags.typesys import Stores, get_typestore

from multinet.importers.common import LinearMap, ModeNames, SourceError, parse_mode_map, run_name
from multinet.importers.donkeycar import mark_corrections
from multinet.importers.rosbag import decode_image
from multinet.modes import OperationMode as O


def test_linear_map_maps_clips_and_reverses() -> None:
    values, clipped = LinearMap.parse("1000,2000").apply(np.array([1000, 1500, 2000, 2100]))
    np.testing.assert_allclose(values, [0, 0.5, 1, 1])
    assert clipped == 1
    flipped, _ = LinearMap(1, -1).apply(np.array([1.0, -1.0, 0.0]))  # REP 103: +1 is left
    np.testing.assert_allclose(flipped, [0, 1, 0.5])
    for bad in ("1", "a,b", "1,1"):
        with pytest.raises(ValueError, match="range|ends"):
            LinearMap.parse(bad)


def test_mode_names_accept_names_aliases_indices_and_maps() -> None:
    op = ModeNames.operation({"6": "correctional"})
    assert op.index("Autonomous") == O.AUTONOMOUS
    assert op.index("user") == O.EXPERT and op.index("local_angle") == O.AUTONOMOUS
    assert op.index(2) == O.CORRECTIONAL and op.index(6) == O.CORRECTIONAL
    assert op.index(7) is None and op.index("warp") is None
    beh = ModeNames.behavioral(parse_mode_map("Left_Lane=direct, Right_Lane=follow"))
    assert beh.index("Right_Lane") == 1 and beh.index("furtive") == 2
    with pytest.raises(ValueError, match="'sideways' is not one of"):
        ModeNames.behavioral({"x": "sideways"})
    with pytest.raises(ValueError, match="must be VALUE=MODE"):
        parse_mode_map("Left_Lane")
    assert isinstance(beh.unknown("zz", "record 3", "--behavior-map"), SourceError)


def test_corrections_are_user_between_pilot_in_one_stretch() -> None:
    E, A, C = O.EXPERT, O.AUTONOMOUS, O.CORRECTIONAL
    op = np.array([E, E, A, A, E, A, E, E, A, E])
    t = np.arange(10) * 0.05
    t[7:] += 5.0  # a pause between frames 6 and 7: two stretches
    got = mark_corrections(op, t, 2.0)
    # frame 4 is bracketed; frames 6 (ends stretch one) and 9 (ends the run) are not
    assert got.tolist() == [E, E, A, A, C, A, E, E, A, E]


@pytest.fixture(scope="module")
def store():
    return get_typestore(Stores.ROS2_HUMBLE)


def _image(store, encoding: str, pixels: np.ndarray, step: int | None = None):
    h, w = pixels.shape[:2]
    c = 1 if pixels.ndim == 2 else pixels.shape[2]
    step = step or w * c
    rows = np.zeros((h, step), np.uint8)
    rows[:, : w * c] = pixels.reshape(h, w * c)
    Header, Time = store.types["std_msgs/msg/Header"], store.types["builtin_interfaces/msg/Time"]
    return store.types["sensor_msgs/msg/Image"](
        header=Header(stamp=Time(sec=0, nanosec=0), frame_id=""), height=h, width=w,
        encoding=encoding, is_bigendian=0, step=step, data=rows.reshape(-1))


def test_decode_raw_images_of_every_supported_encoding(store) -> None:
    rgb = np.random.default_rng(0).integers(0, 255, (4, 5, 3), dtype=np.uint8)
    alpha = np.full((4, 5, 1), 255, np.uint8)
    cases = {
        "rgb8": rgb, "bgr8": rgb[..., ::-1], "rgba8": np.concatenate([rgb, alpha], 2),
        "bgra8": np.concatenate([rgb[..., ::-1], alpha], 2),
    }
    for encoding, pixels in cases.items():
        got = decode_image(_image(store, encoding, pixels, step=32), "t")  # padded rows
        np.testing.assert_array_equal(got, rgb, err_msg=encoding)
    mono = decode_image(_image(store, "mono8", rgb[..., 0]), "t")
    np.testing.assert_array_equal(mono, np.repeat(rgb[..., :1], 3, axis=2))


def test_decode_refuses_unsupported_and_short_images(store) -> None:
    with pytest.raises(SourceError, match=r"topic /d message 3: image encoding '16UC1'"):
        decode_image(_image(store, "16UC1", np.zeros((2, 2, 2), np.uint8)), "topic /d message 3")
    short = _image(store, "rgb8", np.zeros((2, 2, 3), np.uint8))
    short.data = short.data[:5]
    with pytest.raises(SourceError, match="cannot hold"):
        decode_image(short, "t")


def test_run_names_are_file_safe() -> None:
    assert run_name("my tub/2024 (1)") == "my_tub_2024_1"
    assert run_name("...") == "run"
