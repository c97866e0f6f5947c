"""Every data file is opened as a regular file, without waiting: a FIFO, a folder or a device is
refused at once with its kind named (issue 25: a FIFO held a server thread forever)."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest

from multinet.labels import LabelFormatError, labels_path, load_labels
from multinet.quantize import read_gate
from multinet.runs import Run, RunFormatError, RunWriter
from multinet.safe_open import NotRegularFile, check_regular, open_regular, read_regular
from viewer.live import load_npy


def _run(path: Path, n: int = 5) -> Path:
    with RunWriter(path, source="test") as w:
        for i in range(n):
            img = np.full((94, 168, 3), i * 20, np.uint8)
            w.append(img, img, timestamp=i / 30, steer=0.5, motor=0.5, behavioral=0,
                     operation=0)
    return path


@pytest.mark.parametrize("opener", [open_regular, check_regular,
                                    lambda p, what: read_regular(p, 10, what)])
def test_a_fifo_is_refused_at_once(tmp_path: Path, opener) -> None:
    fifo = tmp_path / "pipe"
    os.mkfifo(fifo)
    with pytest.raises(NotRegularFile, match=r"pipe: the sidecar is a named pipe \(FIFO\)"):
        opener(fifo, "sidecar")  # no writer ever opens it: a blocking open would hang here


def test_a_folder_and_a_device_are_refused(tmp_path: Path) -> None:
    with pytest.raises(NotRegularFile, match="is a folder"):
        open_regular(tmp_path, "run file")
    with pytest.raises(NotRegularFile, match="is a character device"):
        open_regular("/dev/zero", "run file")  # would read forever


def test_a_regular_file_reads_as_usual_and_blocks_again(tmp_path: Path) -> None:
    f = tmp_path / "a.json"
    f.write_bytes(b"x" * 100)
    with open_regular(f) as fh:
        assert os.get_blocking(fh.fileno()) and fh.read() == b"x" * 100
    assert read_regular(f, 10) == b"x" * 11  # limit + 1: the caller sees "over the limit"


def test_the_readers_of_our_files_refuse_a_fifo(tmp_path: Path) -> None:
    run = _run(tmp_path / "r.h5")
    os.mkfifo(labels_path(run))
    with Run(run) as r, pytest.raises(LabelFormatError, match="named pipe"):
        load_labels(r)
    os.mkfifo(tmp_path / "pipe.h5")
    with pytest.raises(RunFormatError, match="named pipe"):
        Run(tmp_path / "pipe.h5")
    os.mkfifo(tmp_path / "cache.npy")
    assert load_npy(tmp_path / "cache.npy", (5, 20)) is None  # recomputed, not waited on
    os.mkfifo(tmp_path / "gate.json")
    assert read_gate(tmp_path / "gate.json") is None
