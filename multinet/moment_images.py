"""The four frames of a data moment, read from a run and turned into the network's input.

Decoding JPEG is most of what a moment costs (about 150 us a 94x168 frame on the project's
2-core machine; a moment needs four). So a reader keeps the frames of the last moment it made,
and a moment that follows it (t after t-1, as in validation or playback) decodes only its two
new frames. Frames t-1 and t lie side by side in a camera's JPEG stream, so one read fetches
both, straight from the file (`JpegStreams`). Frames are decoded into a reused uint8 buffer and
converted to float in one pass per moment, into the caller's output tensor.
"""

from __future__ import annotations

import os
from pathlib import Path

import h5py
import numpy as np
import simplejpeg
import torch
import torch.nn.functional as F

from multinet.runs import CAMERAS, Run, RunFormatError

INPUT_SIZE = (94, 168)  # the network's frame size, H x W (the 12x94x168 input of Z2Color)
FLIP_SLOTS = [1, 0, 3, 2]  # flipped moment: [R(t-1), L(t-1), R(t), L(t)], each mirrored
_INV_255 = np.float32(1.0 / 255.0)
_HALF = np.float32(0.5)


def _decode(data: bytes | memoryview, out: np.ndarray) -> None:
    """JPEG -> HxWx3 uint8 into `out`, with libjpeg-turbo's fast integer DCT.

    Measured on the benchmark's frames: 137 us against 160 us a frame, and a mean error against
    the frame before JPEG of 3.13 levels against 3.02 (the JPEG's own); at most 4 levels from
    the exact decode that Run.frame (and so the viewer) gives.
    """
    simplejpeg.decode_jpeg(data, fastdct=True, buffer=out)


def _chunk_positions(ds: h5py.Dataset) -> np.ndarray | None:
    """File position of each chunk of an uncompressed 1-D chunked dataset, in order; else None."""
    if ds.chunks is None or ds.id.get_create_plist().get_nfilters() != 0:
        return None
    size = ds.chunks[0]
    where = np.full(-(-ds.shape[0] // size), -1, dtype=np.int64)

    def visit(chunk: h5py.h5d.StoreInfo) -> None:
        where[chunk.chunk_offset[0] // size] = chunk.byte_offset

    if hasattr(ds.id, "chunk_iter"):  # HDF5 >= 1.12.3: one pass over the chunk index
        ds.id.chunk_iter(visit)
    else:
        for i in range(ds.id.get_num_chunks()):
            visit(ds.id.get_chunk_info(i))
    return None if (where < 0).any() else where


class JpegStreams:
    """The JPEG bytes of a run's frames, read from the file with one os.pread per request.

    Format v1 keeps each camera's JPEG frames as one uncompressed, chunked byte stream, and a
    run file never changes once written; so where each chunk lies in the file is looked up once
    (HDF5's chunk index) and a run of consecutive frames is read without going through h5py:
    frames t-1 and t of a camera measured 33 us against 145 us for two Run.jpeg calls. `open`
    returns None when a file's streams are not laid out that way (compressed, say); the caller
    then uses Run.jpeg.
    """

    def __init__(self, path: Path, offsets: dict[str, np.ndarray], chunks: dict[str, tuple]):
        self._file = open(path, "rb", buffering=0)  # closed with the object, unlike os.open
        self._offsets = offsets  # camera -> (n + 1,) byte offsets of frames in the stream
        self._chunks = chunks  # camera -> (chunk length, (n_chunks,) file position per chunk)

    @staticmethod
    def open(path: Path) -> JpegStreams | None:
        offsets: dict[str, np.ndarray] = {}
        chunks: dict[str, tuple] = {}
        with h5py.File(path, "r") as f:
            for camera in CAMERAS:
                ds = f[f"camera/{camera}"]
                where = _chunk_positions(ds)
                if where is None:
                    return None
                offsets[camera] = f[f"camera/{camera}_offsets"][...]
                chunks[camera] = (ds.chunks[0], where)
        return JpegStreams(path, offsets, chunks)

    def frames(self, camera: str, first: int, count: int) -> list[memoryview]:
        """The JPEG bytes of frames first .. first + count - 1 of one camera."""
        off = self._offsets[camera]
        start, stop = int(off[first]), int(off[first + count])
        size, where = self._chunks[camera]
        pieces = []
        for k in range(start // size, (stop - 1) // size + 1):  # usually one chunk, at most two
            lo, hi = max(start, k * size), min(stop, (k + 1) * size)
            pieces.append(os.pread(self._file.fileno(), hi - lo, int(where[k]) + lo - k * size))
            if len(pieces[-1]) != hi - lo:
                raise RunFormatError(f"{self._file.name}: file is cut short inside frame {first}"
                                     f" of the {camera} camera; validate it")
        data = memoryview(pieces[0] if len(pieces) == 1 else b"".join(pieces))
        return [data[off[i] - start : off[i + 1] - start] for i in range(first, first + count)]

    def close(self) -> None:
        self._file.close()


class MomentImages:
    """Writes the 12x94x168 input of moments of one run: [L(t-1), R(t-1), L(t), R(t)], RGB each.

    Values are x * (1 / 255) - 0.5, in [-0.5, 0.5]: what `multinet.moments.images_to_input`
    gives for the same frames, within 1e-7 (a rounding); or the pixels x as uint8 (see `write`).
    Frames of another size are area-resized to 94x168 before the scaling, as there.
    """

    def __init__(self, run: Run, *, direct: bool = True) -> None:
        """direct: read JPEG bytes with JpegStreams (worth it from a few moments on)."""
        self.run = run
        self._streams = JpegStreams.open(run.path) if direct and run.encoding == "jpeg" else None
        self._buf = np.empty((4, run.height, run.width, 3), np.uint8)  # [Lp, Rp, L, R] HxWx3
        self._held = -2  # the t whose frames are in the buffer; -2: none
        self.decoded = 0  # frames decoded so far, to measure what the reuse saves

    def close(self) -> None:
        if self._streams is not None:
            self._streams.close()
        self.run.close()

    def _read(self, first: int, count: int, slot: int) -> None:
        """Frames first .. first + count - 1 of both cameras into slots slot, slot + 1, ..."""
        for c, camera in enumerate(CAMERAS):
            outs = [self._buf[slot + 2 * j + c] for j in range(count)]
            if self._streams is not None:
                for data, out in zip(self._streams.frames(camera, first, count), outs, strict=True):
                    _decode(data, out)
            else:
                for j, out in enumerate(outs):
                    if self.run.encoding == "jpeg":
                        _decode(self.run.jpeg(first + j, camera), out)
                    else:
                        out[...] = self.run.frame(first + j, camera)
            self.decoded += count

    def load(self, t: int) -> np.ndarray:
        """The frames of moment t as (4, H, W, 3) uint8 [L(t-1), R(t-1), L(t), R(t)].

        t = 0 has no previous frame; frame 0 stands in for it (the viewer asks for frame 0 too).
        The array is the reader's buffer: valid until the next call.
        """
        if t == self._held:
            return self._buf
        if t == 0:
            self._read(0, 1, 2)
            self._buf[0:2] = self._buf[2:4]
        elif t - 1 == self._held:  # the next moment: frames t-1 are already here
            self._buf[0:2] = self._buf[2:4]
            self._read(t, 1, 2)
        elif t == self._held - 1:  # the moment before: its frames t are here
            self._buf[2:4] = self._buf[0:2]
            self._read(t - 1, 1, 0)
        else:
            self._read(t - 1, 2, 0)
        self._held = t
        return self._buf

    def write(self, t: int, out: torch.Tensor, *, flip: bool = False) -> None:
        """Fill `out` (12, 94, 168) with moment t's input, mirrored when `flip`.

        float32 `out`: x * (1 / 255) - 0.5 (`scale_images`); uint8 `out`: the pixels x, for
        a consumer that scales on its GPU (a quarter of the bytes to move).
        Flipped: left and right swap and each is mirrored, so the scene is the mirror image seen
        by the same stereo rig (the caller mirrors the steering to match).
        """
        frames = self.load(t)  # (4, H, W, 3) uint8
        if flip:
            frames = np.ascontiguousarray(frames[FLIP_SLOTS, :, ::-1])  # (4, H, W, 3)
        h, w = frames.shape[1:3]
        src = frames.transpose(0, 3, 1, 2)  # (4, 3, H, W) uint8, a strided view
        if (h, w) != INPUT_SIZE:
            x = torch.from_numpy(np.ascontiguousarray(src)).reshape(12, h, w).float()  # (12, H, W)
            x = F.interpolate(x[None], size=INPUT_SIZE, mode="area")[0]  # (12, 94, 168)
            src = x.view(4, 3, *INPUT_SIZE).numpy()
            if out.dtype == torch.uint8:
                src = src.round()
        dst = out.view(4, 3, *INPUT_SIZE).numpy()
        if out.dtype == torch.uint8:
            np.copyto(dst, src, casting="unsafe")  # HWC -> CHW
        else:
            _scale(src, dst)


def _scale(pixels: np.ndarray, out: np.ndarray) -> None:
    """out = pixels * (1 / 255) - 0.5 in float32, also doing uint8 -> float and HWC -> CHW.

    numpy rather than torch: torch spreads a tensor this size over its intra-op threads, and on
    a busy 2-core machine their spinning made a call take milliseconds (median 57 ms against a
    best of 79 us, measured); numpy is one thread, 156 us a moment, whatever the load.
    """
    np.multiply(pixels, _INV_255, out=out)
    np.subtract(out, _HALF, out=out)


def scale_images(pixels: torch.Tensor) -> torch.Tensor:
    """Pixels 0..255 (uint8, any shape, any device) -> float32 x * (1 / 255) - 0.5.

    For image_dtype="uint8" moments, on the GPU: exactly the values the float32 Dataset gives.
    """
    return pixels.to(torch.float32).mul_(float(_INV_255)).sub_(0.5)


__all__ = ["FLIP_SLOTS", "INPUT_SIZE", "JpegStreams", "MomentImages", "scale_images"]
