"""The four frames of a data moment, read from a run and turned into the network's input.

Decoding JPEG is most of what a moment costs (about 150 us a 94x168 frame on the project's
2-core machine; a moment needs four). So a reader keeps the frames of the last moment it made,
and a moment that follows it (t after t-1, as in validation or playback) decodes only its two
new frames. Frames are decoded into a reused uint8 buffer and converted to float in one pass per
moment, straight into the caller's output tensor, which keeps the work in cache.
"""

from __future__ import annotations

import numpy as np
import simplejpeg
import torch
import torch.nn.functional as F

from multinet.runs import Run

INPUT_SIZE = (94, 168)  # the network's frame size, H x W (the 12x94x168 input of Z2Color)
FLIP_SLOTS = [1, 0, 3, 2]  # flipped moment: [R(t-1), L(t-1), R(t), L(t)], each mirrored
_MINUS_HALF = torch.tensor(-0.5)


class MomentImages:
    """Writes the 12x94x168 input of moments of one run: [L(t-1), R(t-1), L(t), R(t)], RGB each.

    Values are x / 255 - 0.5, in [-0.5, 0.5]: what `multinet.moments.images_to_input` gives for
    the same frames, within 1e-7 (one rounding). Frames of another size are area-resized to
    94x168 before the scaling, as there.
    """

    def __init__(self, run: Run) -> None:
        self.run = run
        self._buf = np.empty((4, run.height, run.width, 3), np.uint8)  # [Lp, Rp, L, R] HxWx3
        self._held = -2  # the t whose frames are in the buffer; -2: none
        self.decoded = 0  # frames decoded so far, to measure what the reuse saves

    def _read(self, frame: int, slot: int) -> None:
        for k, camera in enumerate(("left", "right")):
            out = self._buf[slot + k]
            if self.run.encoding == "jpeg":
                simplejpeg.decode_jpeg(self.run.jpeg(frame, camera), buffer=out)
            else:
                out[...] = self.run.frame(frame, camera)
            self.decoded += 1

    def load(self, t: int) -> np.ndarray:
        """The frames of moment t as (4, H, W, 3) uint8 [L(t-1), R(t-1), L(t), R(t)].

        t = 0 has no previous frame; frame 0 stands in for it (the viewer asks for frame 0 too).
        The array is the reader's buffer: valid until the next call.
        """
        prev = max(t - 1, 0)
        if t == self._held:
            return self._buf
        if prev == self._held and prev != t:  # the next moment: frames t-1 are already here
            self._buf[0:2] = self._buf[2:4]
        elif t == self._held - 1 and prev != t:  # the moment before: its frames t are here
            self._buf[2:4] = self._buf[0:2]
            self._read(prev, 0)
            self._held = t
            return self._buf
        else:
            self._read(prev, 0)
        self._read(t, 2)
        self._held = t
        return self._buf

    def write(self, t: int, out: torch.Tensor, *, flip: bool = False) -> None:
        """Fill `out` (12, 94, 168) float32 with moment t's input, mirrored when `flip`.

        Flipped: left and right swap and each is mirrored, so the scene is the mirror image seen
        by the same stereo rig (the caller mirrors the steering to match).
        """
        frames = self.load(t)  # (4, H, W, 3) uint8
        if flip:
            frames = np.ascontiguousarray(frames[FLIP_SLOTS, :, ::-1])  # (4, H, W, 3)
        h, w = frames.shape[1:3]
        src = torch.from_numpy(frames).permute(0, 3, 1, 2)  # (4, 3, H, W) uint8
        if (h, w) != INPUT_SIZE:
            x = src.reshape(12, h, w).float()  # (12, H, W)
            src = F.interpolate(x[None], size=INPUT_SIZE, mode="area")[0].view(4, 3, *INPUT_SIZE)
        # x / 255 - 0.5 as one pass that also does uint8 -> float32 and HWC -> CHW: measured
        # 136 us a moment against 210 us for copy, divide, subtract (values agree within 1e-7)
        torch.add(_MINUS_HALF, src, alpha=1.0 / 255.0, out=out.view(4, 3, *INPUT_SIZE))


__all__ = ["FLIP_SLOTS", "INPUT_SIZE", "MomentImages"]
