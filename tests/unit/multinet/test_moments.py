"""Data moments on real run files: known frames and signals give known tensors."""

from __future__ import annotations

import pickle
from pathlib import Path

import h5py
import numpy as np
import pytest
import torch

from multinet.labels import apply_edit
from multinet.modes import BehavioralMode, OperationMode
from multinet.moment_images import JpegStreams
from multinet.moments import (
    INPUT_SHAPE,
    MODE_SHAPE,
    MomentConfig,
    MomentDataset,
    MomentError,
    images_to_input,
    moment_at,
    moment_loader,
    scale_images,
    valid_moments,
)
from multinet.runs import Run, RunWriter
from tests.conftest import known_frame

N = 60


def expected_images(t: int, height: int = 94, width: int = 168) -> torch.Tensor:
    """The input of moment t from the known frames, as images_to_input builds it."""
    return images_to_input(
        known_frame(t - 1, 0, height, width), known_frame(t - 1, 1, height, width),
        known_frame(t, 0, height, width), known_frame(t, 1, height, width),
    )


def test_item_has_the_agreed_keys_shapes_and_dtypes(make_run) -> None:
    ds = MomentDataset([make_run(n=N)])
    item = ds[0]
    shapes = {k: (tuple(v.shape), v.dtype) for k, v in item.items()}
    assert shapes == {
        "images": (INPUT_SHAPE, torch.float32),
        "mode": ((3, *MODE_SHAPE), torch.float32),
        "mode_index": ((), torch.int64),
        "targets": ((20,), torch.float32),
        "operation": ((), torch.int64),
        "run": ((), torch.int64),
        "frame": ((), torch.int64),
        "flipped": ((), torch.bool),
    }


@pytest.mark.parametrize("stride", [1, 3])
def test_moment_values_on_a_constructed_run(make_run, stride: int) -> None:
    steer = np.linspace(0.0, 1.0, N)
    motor = np.linspace(0.2, 0.9, N)
    behavioral = np.where(np.arange(N) < 30, BehavioralMode.FOLLOW, BehavioralMode.FURTIVE)
    ds = MomentDataset([make_run(n=N, steer=steer, motor=motor, behavioral=behavioral)],
                       MomentConfig(stride=stride))
    span = 10 * stride
    assert ds.frame_index.tolist() == list(range(1, N - span))  # t-1 .. t+span all exist
    for i in (0, 7, len(ds) - 1):
        item = ds[i]
        t = int(item["frame"])
        # [L(t-1), R(t-1), L(t), R(t)]: raw frames, so exactly the known pixels (within a rounding)
        torch.testing.assert_close(item["images"], expected_images(t), atol=1e-7, rtol=0)
        assert float(item["images"][1, 0, 0]) == pytest.approx(60 / 255 - 0.5)  # G of L(t-1)
        assert float(item["images"][4, 0, 0]) == pytest.approx(180 / 255 - 0.5)  # G of R(t-1)
        future = t + stride * np.arange(1, 11)
        np.testing.assert_allclose(item["targets"][:10], steer[future], atol=1e-6)
        np.testing.assert_allclose(item["targets"][10:], motor[future], atol=1e-6)
        mode = int(behavioral[t])
        assert int(item["mode_index"]) == mode == int(ds.behavioral[i])
        assert torch.equal(item["mode"][mode], torch.ones(MODE_SHAPE))
        assert float(item["mode"].sum()) == MODE_SHAPE[0] * MODE_SHAPE[1]
        assert int(item["operation"]) == OperationMode.EXPERT


def test_a_batch_equals_its_moments_one_by_one(make_run) -> None:
    ds = MomentDataset([make_run(n=N, name="a.h5"), make_run(n=40, name="b.h5")])
    picks = [len(ds) - 1, 3, 4, 30, 3]  # both runs, out of order, a repeat
    batch = ds[picks]
    assert batch["images"].shape == (5, *INPUT_SHAPE)
    for b, i in enumerate(picks):
        for key, value in ds[i].items():
            assert torch.equal(batch[key][b], value), key
    assert batch["run"].tolist() == [1, 0, 0, 0, 0]
    items = ds.__getitems__(picks)
    assert [int(x["frame"]) for x in items] == batch["frame"].tolist()


def test_timestamp_gap_over_two_periods_invalidates_the_moments_across_it(make_run) -> None:
    t = np.arange(N) / 30.0
    t[30:] += 0.5  # frames 29 -> 30 are 17 periods apart
    ds = MomentDataset([make_run(n=N, timestamps=t)])
    frames = set(ds.frame_index.tolist())
    assert frames == {f for f in range(1, N - 10) if not f - 1 <= 29 < f + 10}
    usable = np.ones(N, bool)
    for extra, fine in ((0.9, True), (1.9, False)):  # gaps of 1.9 and 2.9 frame periods
        stamps = np.arange(N) / 30.0
        stamps[30:] += extra / 30
        assert (len(valid_moments(stamps, usable, 1)) == N - 11) is fine


def test_autonomous_moments_are_excluded_and_targets_must_be_human(make_run) -> None:
    op = np.full(N, OperationMode.EXPERT)
    op[20:30] = OperationMode.AUTONOMOUS
    op[30:40] = OperationMode.CORRECTIONAL
    path = make_run(n=N, operation=op)
    ds = MomentDataset([path])
    for i, t in enumerate(ds.frame_index):
        needed = [t, *(t + np.arange(1, 11))]
        assert (op[needed] != OperationMode.AUTONOMOUS).all()
        assert ds.operation[i] == op[t]
    assert OperationMode.CORRECTIONAL in ds.operation  # corrections feed DAgger
    only = MomentDataset([path], MomentConfig(operation_modes=("autonomous",)))
    assert len(only) == 0  # 10 autonomous frames: too few for t and its 10 targets
    every = ("expert", "autonomous", "correctional")
    assert len(MomentDataset([path], MomentConfig(operation_modes=every))) == N - 11


def test_relabelling_changes_the_moments_modes(make_run) -> None:
    path = make_run(n=N)
    apply_edit(Run(path), 10, 25, int(BehavioralMode.FURTIVE), version=0)
    ds = MomentDataset([path])
    expected = np.where((ds.frame_index >= 10) & (ds.frame_index < 25), 2, 0)
    assert ds.behavioral.tolist() == expected.tolist()
    assert ds.labels_versions == [1] and ds.stale_runs() == []
    apply_edit(Run(path), 0, N, int(BehavioralMode.FOLLOW), version=1)
    assert ds.stale_runs() == [0]
    assert set(MomentDataset([path]).behavioral.tolist()) == {int(BehavioralMode.FOLLOW)}


def gradient_run(path: Path, n: int = 30) -> Path:
    """Frames whose red channel grows left to right, green tells left (60) from right (180)."""
    ramp = np.linspace(0, 250, 168).astype(np.uint8)
    with RunWriter(path, encoding="raw", source="test") as w:
        for i in range(n):
            frames = []
            for cam in (0, 1):
                img = known_frame(i, cam)
                img[..., 0] = ramp[None, :]
                frames.append(img)
            w.append(*frames, timestamp=i / 30, steer=0.2 + 0.01 * i, motor=0.7, behavioral=1)
    return path


def test_flip_swaps_mirrors_and_mirrors_steer_on_training_split_only(tmp_path: Path) -> None:
    path = gradient_run(tmp_path / "g.h5")
    config = MomentConfig(flip=True, val_fraction=0.0)
    plain = MomentDataset([path], MomentConfig(val_fraction=0.0), split="train")
    flipped = MomentDataset([path], config, split="train")
    n = len(plain)
    assert len(flipped) == 2 * n and flipped.behavioral.tolist() == 2 * plain.behavioral.tolist()
    for i in (0, n - 1):
        a, b = plain[i], flipped[n + i]
        assert not a["flipped"] and b["flipped"] and a["frame"] == b["frame"]
        x = a["images"].view(4, 3, 94, 168)
        mirrored = x[[1, 0, 3, 2]].flip(-1).reshape(INPUT_SHAPE)  # swap L/R, mirror each
        assert torch.equal(b["images"], mirrored)
        assert float(b["images"][1, 0, 0]) == pytest.approx(180 / 255 - 0.5)  # R's green now L
        assert float(b["images"][0, 0, 0]) > float(b["images"][0, 0, -1])  # the ramp reversed
        torch.testing.assert_close(b["targets"][:10], 1.0 - a["targets"][:10])
        assert torch.equal(b["targets"][10:], a["targets"][10:])
        assert torch.equal(flipped[i]["images"], a["images"])
    assert len(MomentDataset([path], config, split="all")) == n  # no augmentation outside train


def test_frames_larger_than_94x168_are_resized(make_run) -> None:
    ds = MomentDataset([make_run(n=20, height=188, width=336)])
    item = ds[3]
    t = int(item["frame"])
    assert item["images"].shape == INPUT_SHAPE
    torch.testing.assert_close(item["images"], expected_images(t, 188, 336), atol=1e-6, rtol=0)


def test_jpeg_runs_decode_close_and_sequential_moments_reuse_frames(make_run) -> None:
    ds = MomentDataset([make_run(n=N, encoding="jpeg")])
    batch = ds[list(range(len(ds)))]
    for b in (0, 20):
        t = int(batch["frame"][b])
        err = (batch["images"][b] - expected_images(t)).abs().max()
        assert err < 4 / 255  # flat colours survive JPEG within a few levels
    reader = next(iter(ds._readers.values()))
    assert reader.decoded == 2 * len(ds) + 2  # 4 for the first moment, then 2 new frames each


def test_moment_at_matches_the_dataset_and_handles_the_ends(make_run) -> None:
    path = make_run(n=N, behavioral=np.full(N, 2))
    ds = MomentDataset([path], MomentConfig(stride=2))
    with Run(path) as run:
        b = np.asarray(run.behavioral)
        item = ds[5]
        m = moment_at(run, int(item["frame"]), b, stride=2)
        for key in ("images", "mode", "mode_index", "targets", "operation", "frame"):
            assert torch.equal(m[key], item[key]), key
        assert bool(m["valid"])
        first = moment_at(run, 0, b)
        assert not first["valid"]
        torch.testing.assert_close(first["images"][:6], first["images"][6:])  # frame 0 twice
        last = moment_at(run, N - 1, b)
        assert not last["valid"] and torch.isnan(last["targets"]).all()
        with pytest.raises(IndexError, match="frame 60 out of range"):
            moment_at(run, N, b)


def test_index_errors_and_negative_indices(make_run) -> None:
    ds = MomentDataset([make_run(n=N)])
    assert torch.equal(ds[-1]["frame"], ds[len(ds) - 1]["frame"])
    with pytest.raises(IndexError, match="out of range"):
        ds[len(ds)]


@pytest.mark.parametrize(
    ("field", "value"),
    [("stride", 0), ("stride", 1.5), ("operation_modes", ("expert", "pilot")),
     ("operation_modes", ()), ("val_fraction", 1.0), ("val_fraction", -0.1),
     ("segment_frames", 0), ("flip", "yes"), ("split_seed", None)],
)
def test_config_rejects_bad_values_naming_field_and_value(field: str, value: object) -> None:
    with pytest.raises(ValueError, match=field) as err:
        MomentConfig(**{field: value})
    assert repr(value) in str(err.value)


def test_unknown_mode_names_and_bad_arguments_are_clear_errors(tmp_path: Path, make_run) -> None:
    odd = tmp_path / "odd.h5"
    with RunWriter(odd, encoding="raw", behavioral_names=("direct", "hover", "furtive")) as w:
        for i in range(20):
            w.append(known_frame(i, 0), known_frame(i, 1), timestamp=i / 30, steer=0.5,
                     motor=0.5, behavioral=0)
    with pytest.raises(MomentError, match="hover"):
        MomentDataset([odd])
    with pytest.raises(ValueError, match="split"):
        MomentDataset([make_run()], split="test")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="at least one run"):
        MomentDataset([])


def test_fingerprint_names_runs_config_and_split(make_run) -> None:
    a, b = make_run(name="a.h5"), make_run(name="b.h5")
    f = MomentDataset([a, b]).fingerprint()
    assert f == MomentDataset([a, b]).fingerprint()
    others = {
        MomentDataset([a]).fingerprint(),
        MomentDataset([b, a]).fingerprint(),
        MomentDataset([a, b], MomentConfig(stride=3)).fingerprint(),
        MomentDataset([a, b], split="train").fingerprint(),
    }
    assert f not in others and len(others) == 4


def test_dataset_pickles_without_open_files_and_reads_after(make_run) -> None:
    ds = MomentDataset([make_run(n=N)])
    before = ds[4]
    clone = pickle.loads(pickle.dumps(ds))
    assert torch.equal(clone[4]["images"], before["images"])


def test_loader_with_two_worker_processes_delivers_the_same_moments(make_run) -> None:
    ds = MomentDataset([make_run(n=N, behavioral=np.arange(N) % 3)])
    loader = moment_loader(ds, 6, num_workers=2, seed=3)
    batches = list(loader)
    assert len(batches) == len(loader.sampler) == len(ds) // 6
    for batch, indices in zip(batches, loader.sampler, strict=True):
        assert batch["images"].shape == (6, *INPUT_SHAPE)
        assert torch.bincount(batch["mode_index"], minlength=3).tolist() == [2, 2, 2]
        assert torch.equal(batch["images"], ds[indices]["images"])
    ordered = moment_loader(ds, 8, balanced=False, shuffle=False, num_workers=0, drop_last=False)
    assert torch.cat([b["frame"] for b in ordered]).tolist() == ds.frame_index.tolist()
    default = torch.utils.data.DataLoader(ds, batch_size=4, num_workers=2)
    first = next(iter(default))
    assert torch.equal(first["images"], ds[[0, 1, 2, 3]]["images"])


def test_uint8_images_scale_to_exactly_the_float_input(make_run) -> None:
    path = make_run(n=N, encoding="jpeg")
    floats = MomentDataset([path])[[0, 9, 30]]["images"]
    pixels = MomentDataset([path], image_dtype="uint8")[[0, 9, 30]]["images"]
    assert pixels.dtype == torch.uint8 and pixels.shape == (3, *INPUT_SHAPE)
    assert torch.equal(scale_images(pixels), floats)
    with pytest.raises(ValueError, match="image_dtype"):
        MomentDataset([path], image_dtype="float16")  # type: ignore[arg-type]


def recompressed(src: Path, dst: Path) -> Path:
    """A copy of a JPEG run whose camera streams are gzip-compressed (another writer's choice)."""
    with h5py.File(src, "r") as a, h5py.File(dst, "w") as b:
        for key, value in a.attrs.items():
            b.attrs[key] = value
        for name in a:
            a.copy(a[name], b, name=name)
        for camera in ("left", "right"):
            data = a[f"camera/{camera}"][...]
            del b[f"camera/{camera}"]
            b.create_dataset(f"camera/{camera}", data=data, chunks=(4096,), compression="gzip")
    return dst


def test_direct_jpeg_reads_match_h5py_and_other_layouts_fall_back(make_run, tmp_path: Path) -> None:
    path = make_run(n=N, encoding="jpeg")
    streams = JpegStreams.open(path)
    assert streams is not None
    with Run(path) as run:
        got = streams.frames("right", 10, 3)
        assert [bytes(g) for g in got] == [run.jpeg(i, "right") for i in (10, 11, 12)]
    streams.close()
    other = recompressed(path, tmp_path / "gzip.h5")
    assert JpegStreams.open(other) is None
    picks = [0, 5, 6, 40]
    fallback, direct = MomentDataset([other])[picks], MomentDataset([path])[picks]
    assert torch.equal(fallback["images"], direct["images"])


def test_open_run_files_are_capped(make_run, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr("multinet.moments.MAX_OPEN_RUNS", 1)
    ds = MomentDataset([make_run(n=N, name="a.h5"), make_run(n=N, name="b.h5")])
    a, b = ds[0]["images"], ds[len(ds) - 1]["images"]
    assert len(ds._readers) == 1
    assert torch.equal(ds[0]["images"], a) and torch.equal(ds[len(ds) - 1]["images"], b)
