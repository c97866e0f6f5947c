"""Hostile files found in review, each built here with plain h5py: a JSON scan that must stay
linear, partial files (a killed drive's) that must not reach outside themselves or allocate what
they merely declare, a 1-byte JPEG frame, and camera parameters that overflow."""

from __future__ import annotations

from pathlib import Path

import h5py
import numpy as np
import pytest

from multinet.h5_safety import InvalidJsonError, json_depth, parse_json
from multinet.runs import Run, RunFormatError
from multinet.validate import validate
from tests.hostile_files import replace, root_attr, write_plain


@pytest.mark.timeout(20)
def test_an_unclosed_string_of_escapes_is_scanned_in_linear_time(tmp_path: Path) -> None:
    """`["` then `\\"` a million times: the old string-skipping regex took hours on this."""
    text = '["' + '\\"' * ((1 << 20) // 2 - 2)
    assert len(text) < 1 << 20
    assert json_depth(text) == 1
    with pytest.raises(InvalidJsonError, match="not valid JSON"):
        parse_json(text)
    assert json_depth("[" * 1_000_000, limit=32) == 33  # stops as soon as it is too deep
    path = write_plain(tmp_path / "escapes.h5", edit=root_attr(text))
    assert isinstance(validate(path), list)  # it returns: refused or kept as text
    try:
        with Run(path) as run:
            assert len(run) == 3
    except RunFormatError:
        pass


def _one_byte_last_frame(f: h5py.File, folder: Path) -> None:
    for side in ("left", "right"):
        off = f[f"camera/{side}_offsets"][...]
        stream = f[f"camera/{side}"][...].tobytes()[: off[2]] + b"\xff"
        replace(f"camera/{side}", np.frombuffer(stream, np.uint8))(f, folder)
        replace(f"camera/{side}_offsets", np.array([0, off[1], off[2], off[2] + 1]))(f, folder)


def test_a_one_byte_jpeg_frame_is_named_not_a_traceback(tmp_path: Path) -> None:
    path = write_plain(tmp_path / "tiny.h5", edit=_one_byte_last_frame)
    problems = validate(path)
    assert any("/camera/left: a frame of 1 byte(s), fewer than the 4" in p for p in problems), \
        problems
    with Run(path) as run, pytest.raises(RunFormatError, match="a frame of 1 byte"):
        run.jpeg(2)
