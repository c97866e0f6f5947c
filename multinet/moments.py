"""Data moments: what the network sees and what it must predict at one instant of a run.

A moment at frame t is the paper's unit of training data: four RGB images, left and right at
t-1 and t, stacked as 12 channels; the behavioral mode as a one-hot 3x13x26 tensor; and as
targets the next 10 steer then 10 motor values, `stride` frames apart. `MomentDataset` serves the
valid moments of many runs to a trainer, split by contiguous segment (`multinet.sampling`).
"""

from __future__ import annotations

import hashlib
import json
import math
from collections import OrderedDict
from collections.abc import Sequence
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Literal

import numpy as np
import torch
import torch.nn.functional as F
import torch.utils.data

from multinet.labels import load_labels
from multinet.modes import BEHAVIORAL_NAMES, OPERATION_NAMES
from multinet.moment_images import MomentImages, scale_images
from multinet.runs import Run
from multinet.sampling import ModeBalancedBatchSampler, validation_frames

INPUT_SHAPE = (12, 94, 168)  # channels: L(t-1) RGB, R(t-1) RGB, L(t) RGB, R(t) RGB
MODE_SHAPE = (13, 26)  # the spatial size of conv1's output after its max pool
N_STEPS = 10  # predicted steer and motor values per moment


def images_to_input(
    left_prev: np.ndarray, right_prev: np.ndarray, left: np.ndarray, right: np.ndarray
) -> torch.Tensor:
    """Four HxWx3 uint8 frames -> the 12x94x168 float input in [-0.5, 0.5].

    Channel order is [L(t-1), R(t-1), L(t), R(t)], each RGB. Frames larger (or smaller) than
    94x168 are resized with area averaging, as the car's camera frames would be.
    """
    stack = np.concatenate([left_prev, right_prev, left, right], axis=2)  # (H, W, 12) uint8
    x = torch.from_numpy(np.ascontiguousarray(stack)).permute(2, 0, 1).float()  # (12, H, W)
    if x.shape[1:] != INPUT_SHAPE[1:]:
        x = F.interpolate(x[None], size=INPUT_SHAPE[1:], mode="area")[0]
    return x.div_(255.0).sub_(0.5)  # (12, 94, 168)


def mode_to_input(mode: int, n_modes: int = 3) -> torch.Tensor:
    """The behavioral mode as an n_modes x 13 x 26 one-hot tensor (channel `mode` all ones)."""
    if not 0 <= mode < n_modes:
        raise ValueError(f"behavioral mode {mode} outside 0..{n_modes - 1}")
    out = torch.zeros((n_modes, *MODE_SHAPE))
    out[mode] = 1.0
    return out  # (n_modes, 13, 26)


# ---------------------------------------------------------------------------------------------
# The Dataset: which moments exist, and how they are delivered.

INDEX_VERSION = 1  # bump when the rules that pick valid moments change: it enters fingerprints
MAX_OPEN_RUNS = 32  # run files held open per process; each holds HDF5 chunk caches
Split = Literal["train", "val", "all"]


class MomentError(ValueError):
    """A run cannot give data moments (unknown mode names, for instance); the message says why."""


@dataclass
class MomentConfig:
    """How moments are cut from runs and split; stored (via the fingerprint) with a checkpoint."""

    stride: int = 1  # frames between predicted steps: 1 = 33 ms as the paper says; its code used 3
    operation_modes: tuple[str, ...] = ("expert", "correctional")  # who drove: not the network
    flip: bool = False  # mirror augmentation (doubles the moments), training split only
    val_fraction: float = 0.1
    segment_frames: int = 300  # contiguous split unit: 10 s at 30 Hz, far longer than a moment
    split_seed: int = 0

    def __post_init__(self) -> None:
        if isinstance(self.stride, bool) or not isinstance(self.stride, int) or self.stride < 1:
            raise ValueError(f"stride must be a whole number of frames >= 1, got {self.stride!r}")
        modes = self.operation_modes
        self.operation_modes = (modes,) if isinstance(modes, str) else tuple(modes)
        unknown = [m for m in self.operation_modes if m not in OPERATION_NAMES]
        if unknown or not self.operation_modes:
            raise ValueError(
                f"operation_modes must name some of {', '.join(OPERATION_NAMES)}, "
                f"got {self.operation_modes!r}"
            )
        if not isinstance(self.flip, bool):
            raise ValueError(f"flip must be True or False, got {self.flip!r}")
        if not 0.0 <= self.val_fraction < 1.0:
            raise ValueError(f"val_fraction must be in [0, 1), got {self.val_fraction!r}")
        if not isinstance(self.segment_frames, int) or self.segment_frames < 1:
            raise ValueError(f"segment_frames must be an int >= 1, got {self.segment_frames!r}")
        if not isinstance(self.split_seed, int):
            raise ValueError(f"split_seed must be an int, got {self.split_seed!r}")

    @property
    def span(self) -> int:
        """Frames a moment needs beyond t: its last target is t + 10 * stride."""
        return N_STEPS * self.stride


def target_frames(t: int | np.ndarray, stride: int) -> np.ndarray:
    """Frames of the 10 targets of moment(s) t: t + k * stride, k = 1..10; shape (..., 10)."""
    return np.asarray(t)[..., None] + stride * np.arange(1, N_STEPS + 1)


def _window_any(flags: np.ndarray, starts: np.ndarray, length: int) -> np.ndarray:
    """For each start s: is any of flags[s : s + length] True? Cumulative sums, O(n)."""
    cum = np.concatenate(([0], np.cumsum(flags, dtype=np.int64)))
    return cum[starts + length] - cum[starts] > 0


def gap_frames(timestamps: np.ndarray) -> np.ndarray:
    """(n,) bool: True at frame i when the gap to frame i + 1 exceeds two frame periods.

    The period is the median gap, which a few dropped frames do not move.
    """
    gaps = np.diff(np.asarray(timestamps, dtype=np.float64))
    if gaps.size == 0:
        return np.zeros(len(timestamps), dtype=bool)
    return np.append(gaps > 2.0 * float(np.median(gaps)), False)


def moment_frames(t: np.ndarray, stride: int) -> np.ndarray:
    """(m, 12) the frames moment(s) t are made of: images t-1 and t, then the 10 targets."""
    t = np.asarray(t, dtype=np.int64)
    return np.concatenate((t[:, None] - 1, t[:, None], target_frames(t, stride)), axis=1)


def excluded_moments(t: np.ndarray, stride: int, excluded: np.ndarray) -> np.ndarray:
    """(m,) bool: is moment t out because a person excluded one of its frames?

    The one rule for exclusions (`multinet.labels`, Labels.excluded): a moment is out if ANY of
    its 2 image frames or 10 target frames is excluded. Training, evaluation, experiments,
    DAgger and the server's scores all reach it through `valid_moments`.
    """
    return np.asarray(excluded, dtype=bool)[moment_frames(t, stride)].any(axis=1)


def valid_moments(
    timestamps: np.ndarray, usable: np.ndarray, stride: int, side: np.ndarray | None = None,
    excluded: np.ndarray | None = None,
) -> np.ndarray:
    """Frames t (int64, ascending) that make valid moments.

    Valid: frames t-1 .. t + 10 * stride exist with no timestamp gap over two frame periods;
    t and its 10 target frames are `usable` (their operation mode is one trained on: the targets
    must be a person's driving, not the network's); when `side` is given, every frame of
    t-1 .. t + 10 * stride has side True, so no frame serves both training and validation; and,
    when `excluded` is given, no frame of the moment is excluded (`excluded_moments`).
    """
    n, span = len(timestamps), N_STEPS * stride
    t = np.arange(1, n - span, dtype=np.int64)  # (m,) t-1 >= 0 and t + span <= n - 1
    if t.size == 0:
        return t
    ok = ~_window_any(gap_frames(timestamps), t - 1, span + 1)  # gaps between t-1 .. t+span
    needed = np.concatenate((t[:, None], target_frames(t, stride)), axis=1)  # (m, 11)
    ok &= usable[needed].all(axis=1)
    if side is not None:
        ok &= ~_window_any(~side, t - 1, span + 2)
    if excluded is not None:
        ok &= ~excluded_moments(t, stride, excluded)
    return t[ok]


def _name_map(names: tuple[str, ...], known: tuple[str, ...], what: str, path: Path) -> np.ndarray:
    """A run's own mode indices -> the global BehavioralMode / OperationMode indices, by name."""
    unknown = [n for n in names if n not in known]
    if unknown:
        raise MomentError(
            f"{path}: {what} modes {unknown} are not among {', '.join(known)}; relabel the run"
        )
    return np.array([known.index(n) for n in names], dtype=np.int64)


@dataclass
class RunMoments:
    """The valid moments of one run, with what is needed to build them without the file."""

    path: Path
    run_id: str
    labels_version: int
    frames: np.ndarray  # (m,) int64 frame t of each moment
    behavioral: np.ndarray  # (m,) int64 BehavioralMode of each moment (effective labels)
    operation: np.ndarray  # (m,) int64 OperationMode of each moment
    steer: np.ndarray  # (n,) float32 the run's whole steering signal
    motor: np.ndarray  # (n,) float32 the run's whole motor signal


def index_run(path: Path, config: MomentConfig, split: Split) -> RunMoments:
    """Open a run, find its valid moments for `split`, and close it again."""
    with Run(path) as run:
        behavioral = _name_map(run.behavioral_names, BEHAVIORAL_NAMES, "behavioral", path)
        operation = _name_map(run.operation_names, OPERATION_NAMES, "operation", path)
        labels = load_labels(run)
        op = operation[run.operation]  # (n,) OperationMode per frame
        usable = np.isin(op, [OPERATION_NAMES.index(m) for m in config.operation_modes])
        side = None
        if split != "all":
            val = validation_frames(
                run.run_id, len(run), segment_frames=config.segment_frames,
                val_fraction=config.val_fraction, seed=config.split_seed,
            )
            side = val if split == "val" else ~val
        excluded = labels.excluded(len(run))  # frames a person left out of the data
        frames = valid_moments(run.timestamps, usable, config.stride, side, excluded)
        return RunMoments(
            path=Path(path),
            run_id=run.run_id,
            labels_version=labels.version,
            frames=frames,
            behavioral=behavioral[labels.apply_to(run.behavioral)][frames],
            operation=op[frames],
            steer=np.asarray(run.steer, dtype=np.float32),
            motor=np.asarray(run.motor, dtype=np.float32),
        )


def moment_at(run: Run, t: int, behavioral: np.ndarray, stride: int = 1) -> dict[str, torch.Tensor]:
    """One moment from an open Run, for the viewer and closed loop (any frame, valid or not).

    `behavioral` is the run's per-frame modes, normally `effective_behavioral(run)`. At t = 0
    frame 0 stands in for the missing previous frame; targets past the end of the run are NaN;
    `valid` says whether the Dataset would hold this moment (operation modes aside).
    Returns images (12, 94, 168), mode (3, 13, 26), mode_index (), targets (20,), operation (),
    frame (), valid () bool.
    """
    n = len(run)
    if not 0 <= t < n:
        raise IndexError(f"frame {t} out of range for a run of {n} frames")
    behavioral_map = _name_map(run.behavioral_names, BEHAVIORAL_NAMES, "behavioral", run.path)
    operation_map = _name_map(run.operation_names, OPERATION_NAMES, "operation", run.path)
    mode = int(behavioral_map[int(behavioral[t])])
    images = torch.empty(INPUT_SHAPE)  # (12, 94, 168)
    MomentImages(run, direct=False).write(t, images)  # one moment: no stream setup
    tf = target_frames(t, stride)  # (10,)
    inside = tf < n
    steer = np.full(N_STEPS, np.nan, np.float32)
    motor = np.full(N_STEPS, np.nan, np.float32)
    steer[inside], motor[inside] = run.steer[tf[inside]], run.motor[tf[inside]]
    valid = t >= 1 and bool(inside.all())
    if valid:
        valid = not gap_frames(run.timestamps)[t - 1 : t + N_STEPS * stride].any()
    return {
        "images": images,
        "mode": mode_to_input(mode),
        "mode_index": torch.tensor(mode),
        "targets": torch.from_numpy(np.concatenate([steer, motor])),  # (20,)
        "operation": torch.tensor(int(operation_map[int(run.operation[t])])),
        "frame": torch.tensor(t),
        "valid": torch.tensor(valid),
    }


def _batch_tensor(shape: tuple[int, ...], dtype: torch.dtype, shared: bool) -> torch.Tensor:
    """An empty tensor; in a DataLoader worker (and `shared`), made in shared memory at once.

    A worker's result travels to the trainer through shared memory; a tensor made elsewhere is
    copied there when sent. Making it there saves that copy, as default_collate does too.
    """
    if not shared or torch.utils.data.get_worker_info() is None:
        return torch.empty(shape, dtype=dtype)
    like = torch.empty(0, dtype=dtype)
    return like.new(like._typed_storage()._new_shared(math.prod(shape))).view(shape)


class MomentDataset(torch.utils.data.Dataset):
    """The data moments of many runs: a torch Dataset for training and validation.

    The index (which moments are valid, their modes) is built once, when the Dataset is made,
    from the runs' signals and effective labels; frames are read only when a moment is asked
    for. Run files open lazily in each process that reads (DataLoader workers included) and at
    most MAX_OPEN_RUNS at a time. With `config.flip` on the training split every moment appears
    twice: index i < n as recorded, i >= n mirrored (steer -> 1 - steer).

    Items are dicts: images (12, 94, 168) float32 in [-0.5, 0.5] with channels
    [L(t-1), R(t-1), L(t), R(t)] RGB each; mode (3, 13, 26) float32 one-hot; mode_index ()
    int64; targets (20,) float32, 10 steer then 10 motor at t + k * stride, k = 1..10;
    operation () int64; run () int64 (index into .runs); frame () int64 (t); flipped () bool.
    Index with a list of ints to get one batch of (B, ...) tensors built in one pass: faster
    than collating single moments (see `moment_loader`). With image_dtype="uint8", images are
    the pixels 0..255 in the same layout, a quarter of the bytes to move through worker
    processes and to a GPU; `scale_images` (on the GPU) then gives the float32 input exactly.
    """

    def __init__(
        self,
        runs: Sequence[Path | str],
        config: MomentConfig = MomentConfig(),  # noqa: B008 (a dataclass copied below, not shared)
        split: Split = "all",
        *,
        image_dtype: Literal["float32", "uint8"] = "float32",
    ) -> None:
        if split not in ("train", "val", "all"):
            raise ValueError(f"split must be 'train', 'val' or 'all', got {split!r}")
        if len(runs) == 0:
            raise ValueError("a MomentDataset needs at least one run file")
        self.config = replace(config)
        self.split = split
        if image_dtype not in ("float32", "uint8"):
            raise ValueError(f"image_dtype must be 'float32' or 'uint8', got {image_dtype!r}")
        self.image_dtype = torch.float32 if image_dtype == "float32" else torch.uint8
        self.runs = [Path(p) for p in runs]
        index = [index_run(p, self.config, split) for p in self.runs]
        self.run_ids = [r.run_id for r in index]
        self.labels_versions = [r.labels_version for r in index]
        self._steer = [r.steer for r in index]
        self._motor = [r.motor for r in index]
        counts = [len(r.frames) for r in index]
        self.mirrored = self.config.flip and split == "train"  # mirrored copies follow
        self._n_recorded = sum(counts)  # moments as recorded; mirrored ones follow them
        reps = 2 if self.mirrored else 1
        # per moment (len,): its run (index into .runs), its frame t, its modes
        self.run_index = np.tile(np.repeat(np.arange(len(index), dtype=np.int64), counts), reps)
        self.frame_index = np.tile(np.concatenate([r.frames for r in index]), reps)
        self.behavioral = np.tile(np.concatenate([r.behavioral for r in index]), reps)
        self.operation = np.tile(np.concatenate([r.operation for r in index]), reps)
        self._readers: OrderedDict[int, MomentImages] = OrderedDict()
        self._offsets = self.config.stride * np.arange(1, N_STEPS + 1)  # (10,)

    def __len__(self) -> int:
        return len(self.behavioral)

    def fingerprint(self) -> str:
        """What data this is: run ids, config and split (not label edits; see labels_versions)."""
        blob = json.dumps(
            {"index": INDEX_VERSION, "runs": self.run_ids, "config": asdict(self.config),
             "split": self.split},
            sort_keys=True,
        )
        return hashlib.sha256(blob.encode()).hexdigest()[:16]

    def stale_runs(self) -> list[int]:
        """Runs (indices into .runs) relabelled since this Dataset's index was built.

        The index reads the labels once; a new MomentDataset picks up later edits.
        """
        stale = []
        for r, path in enumerate(self.runs):
            with Run(path) as run:
                if load_labels(run).version != self.labels_versions[r]:
                    stale.append(r)
        return stale

    def __getstate__(self) -> dict:
        """Open run files stay behind when the Dataset is pickled (spawned workers reopen)."""
        state = self.__dict__.copy()
        state["_readers"] = OrderedDict()
        return state

    def _reader(self, r: int) -> MomentImages:
        reader = self._readers.get(r)
        if reader is None:
            if len(self._readers) >= MAX_OPEN_RUNS:
                self._readers.popitem(last=False)[1].close()
            reader = self._readers[r] = MomentImages(Run(self.runs[r]))
        self._readers.move_to_end(r)
        return reader

    def _check(self, indices: np.ndarray) -> np.ndarray:
        """Indices in 0..len-1; negatives count from the end, as in Python."""
        n = len(self)
        bad = indices[(indices < -n) | (indices >= n)]
        if bad.size:
            raise IndexError(f"moment {int(bad[0])} out of range for a dataset of {n} moments")
        return indices % n

    def batch(
        self, indices: Sequence[int] | np.ndarray, *, shared: bool = True
    ) -> dict[str, torch.Tensor]:
        """Moments `indices` as one batch: every value gains a leading (B,) dimension.

        shared: in a DataLoader worker, build the images in shared memory, where the batch
        travels to the trainer (False when a collate function copies them anyway).
        """
        idx = self._check(np.asarray(indices, dtype=np.int64).reshape(-1))  # (B,)
        runs, frames = self.run_index[idx], self.frame_index[idx]
        flipped = idx >= self._n_recorded
        shape = (idx.size, *INPUT_SHAPE)
        images = _batch_tensor(shape, self.image_dtype, shared)  # (B, 12, 94, 168)
        for b in np.lexsort((frames, runs)):  # in frame order per run, so neighbours share frames
            self._reader(int(runs[b])).write(int(frames[b]), images[b], flip=bool(flipped[b]))
        modes = torch.from_numpy(self.behavioral[idx])  # (B,)
        mode = torch.zeros((idx.size, len(BEHAVIORAL_NAMES), *MODE_SHAPE))  # (B, 3, 13, 26)
        mode[torch.arange(idx.size), modes] = 1.0
        return {
            "images": images,
            "mode": mode,
            "mode_index": modes,
            "targets": torch.from_numpy(self._targets(runs, frames, flipped)),  # (B, 20)
            "operation": torch.from_numpy(self.operation[idx]),
            "run": torch.from_numpy(runs),
            "frame": torch.from_numpy(frames),
            "flipped": torch.from_numpy(flipped),
        }

    def _targets(self, runs: np.ndarray, frames: np.ndarray, flipped: np.ndarray) -> np.ndarray:
        """(B, 20) float32: 10 steer then 10 motor; steer mirrored about 0.5 where flipped."""
        out = np.empty((runs.size, 2 * N_STEPS), np.float32)
        tf = frames[:, None] + self._offsets  # (B, 10)
        for r in np.unique(runs):
            sel = runs == r
            out[sel, :N_STEPS] = self._steer[r][tf[sel]]
            out[sel, N_STEPS:] = self._motor[r][tf[sel]]
        out[flipped, :N_STEPS] = 1.0 - out[flipped, :N_STEPS]
        return out

    def targets(self, indices: Sequence[int] | np.ndarray) -> np.ndarray:
        """(B, 20) float32 targets of moments `indices`, without reading any image."""
        idx = self._check(np.asarray(indices, dtype=np.int64).reshape(-1))  # (B,)
        return self._targets(self.run_index[idx], self.frame_index[idx], idx >= self._n_recorded)

    def __getitem__(self, i: int | Sequence[int] | np.ndarray) -> dict[str, torch.Tensor]:
        """One moment (an int), or a batch of them (a list or array of ints)."""
        if isinstance(i, (int, np.integer)):
            return {k: v[0] for k, v in self.batch([int(i)]).items()}
        return self.batch(i)

    def __getitems__(self, indices: list[int]) -> list[dict[str, torch.Tensor]]:
        """What DataLoader's automatic batching calls: one batched fetch, then split per moment."""
        batch = self.batch(indices, shared=False)  # default_collate copies into shared memory
        return [{k: v[b] for k, v in batch.items()} for b in range(len(indices))]


def moment_loader(
    dataset: MomentDataset,
    batch_size: int,
    *,
    balanced: bool = True,
    shuffle: bool = True,
    seed: int = 0,
    num_workers: int = 2,
    num_replicas: int = 1,
    rank: int = 0,
    drop_last: bool = True,
    **loader_kwargs: object,
) -> torch.utils.data.DataLoader:
    """A DataLoader that fetches whole batches (`MomentDataset.batch`), one per worker call.

    balanced: mode-equalized batches (ModeBalancedBatchSampler, call its set_epoch through
    `loader.sampler.set_epoch`); otherwise a shuffled (or, for validation, ordered) pass over
    every moment once. Remaining keyword arguments go to DataLoader (pin_memory, ...).
    """
    sampler: torch.utils.data.Sampler[list[int]]
    if balanced:
        sampler = ModeBalancedBatchSampler(
            dataset.behavioral, batch_size, seed=seed, num_replicas=num_replicas, rank=rank,
            drop_last=drop_last,
        )
    else:
        generator = torch.Generator().manual_seed(seed)
        order = (
            torch.utils.data.RandomSampler(dataset, generator=generator)
            if shuffle else torch.utils.data.SequentialSampler(dataset)
        )
        sampler = torch.utils.data.BatchSampler(order, batch_size, drop_last=drop_last)
    return torch.utils.data.DataLoader(
        dataset, sampler=sampler, batch_size=None, num_workers=num_workers,
        persistent_workers=num_workers > 0, **loader_kwargs,  # type: ignore[arg-type]
    )


__all__ = [
    "INPUT_SHAPE",
    "MODE_SHAPE",
    "N_STEPS",
    "MomentConfig",
    "MomentDataset",
    "MomentError",
    "ModeBalancedBatchSampler",
    "RunMoments",
    "excluded_moments",
    "gap_frames",
    "images_to_input",
    "index_run",
    "mode_to_input",
    "moment_at",
    "moment_frames",
    "moment_loader",
    "scale_images",
    "target_frames",
    "valid_moments",
]
