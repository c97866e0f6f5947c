"""Reading a peer's recording as untrusted data: files only inside it, JSON and images with limits.

A tub or bag comes from someone else. Its catalog may name `../../../outside/private.jpg`, an
absolute path, or an image that is a symlink out of the folder; its JSON may be nested a
hundred thousand levels deep or not be UTF-8; its "image" may be anything, or a few bytes that
declare a billion pixels. Each of these becomes a SourceError naming the file and the reason,
never a traceback and never a file read from outside the source folder.
"""

from __future__ import annotations

import io
import json
import reprlib
from pathlib import Path
from typing import Any

import numpy as np
from PIL import Image, UnidentifiedImageError

from multinet.importers.common import SourceError
from multinet.safe_open import check_regular, open_regular

# A car camera's frame is far smaller (DonkeyCar: 160x120); larger is a decompression bomb.
MAX_SOURCE_PIXELS = 4096 * 4096
IMAGE_ERRORS = (OSError, UnidentifiedImageError, Image.DecompressionBombError, ValueError,
                SyntaxError)  # PIL raises SyntaxError for some malformed headers
JSON_NAMES = {dict: "an object", list: "a list", str: "a string", bool: "true or false"}


def inside_source(root: Path, path: Path, where: str) -> Path:
    """`path` when it lies inside the source folder `root` with every symlink resolved.

    A missing file is returned as it is (the caller says it is missing); one that leads out of
    the folder, by `..`, an absolute name or a symlink, is a SourceError.
    """
    try:
        real = path.resolve()  # follows the symlinks that exist; a missing tail stays as named
    except (OSError, RuntimeError) as e:  # symlink loops
        raise SourceError(f"{where}: {path.name} cannot be resolved ({e})") from None
    if not real.is_relative_to(root.resolve()):
        raise SourceError(f"{where}: {path} leads outside the source folder {root}; an import "
                          "reads only files inside it")
    return path


def check_member_name(name: object, where: str) -> str:
    """A file name a catalog gives, as text: relative, without `..` (it is joined to the folder)."""
    text = str(name)
    if not text or "\x00" in text or Path(text).is_absolute() or ".." in Path(text).parts:
        raise SourceError(f"{where}: the file name {text[:80]!r} is absolute or climbs out with "
                          "'..'; an import reads only files inside the source folder")
    return text


def read_text(path: Path, what: str) -> str:
    """A source's text file as UTF-8; SourceError when missing or not text."""
    try:
        with open_regular(path, what) as fh:  # a FIFO in a tub or dataset would hang the import
            return fh.read().decode("utf-8")
    except FileNotFoundError:
        raise SourceError(f"{path}: missing ({what})") from None
    except UnicodeDecodeError as e:
        raise SourceError(f"{path}: {what} is not UTF-8 text ({e.reason} at byte {e.start})") \
            from None
    except OSError as e:
        raise SourceError(f"{path}: {what} cannot be read ({e.strerror or e})") from None


def parse_json(text: str, where: str) -> Any:
    """JSON from a source; SourceError when malformed or nested too deep to parse."""
    try:
        return json.loads(text)
    except json.JSONDecodeError as e:
        raise SourceError(f"{where} is not valid JSON ({e.msg})") from None
    except RecursionError:
        raise SourceError(f"{where} is JSON nested too deeply to read") from None


def expect(value: Any, kind: type | tuple[type, ...], where: str) -> Any:
    """`value` when it is of `kind` (a JSON type), else a SourceError saying what was found."""
    kinds = kind if isinstance(kind, tuple) else (kind,)
    if isinstance(value, kinds) and not (isinstance(value, bool) and bool not in kinds):
        return value
    want = " or ".join(dict.fromkeys(JSON_NAMES.get(k, "a number") for k in kinds))
    raise SourceError(f"{where} is {reprlib.repr(value)}, expected {want}")


def finite_number(value: Any, where: str) -> float:
    """A JSON number that is finite, as float; SourceError for text, null, NaN or infinity."""
    expect(value, (int, float), where)
    if not np.isfinite(value):
        raise SourceError(f"{where} is {value!r}, expected a finite number")
    return float(value)


def _open(source: Path | bytes) -> Any:
    if isinstance(source, bytes):
        return Image.open(io.BytesIO(source))
    check_regular(source, "image")  # PIL opens by path: a FIFO would block
    return Image.open(source)


def _check_size(img: Any, where: str) -> None:
    if img.width * img.height > MAX_SOURCE_PIXELS:
        raise SourceError(f"{where}: a {img.width}x{img.height} image is larger than a camera "
                          f"frame can be ({MAX_SOURCE_PIXELS:,} pixels at most)")


def image_size(source: Path | bytes, where: str) -> tuple[int, int]:
    """(height, width) of an image, read from its header; SourceError when it is no image."""
    try:
        with _open(source) as img:
            _check_size(img, where)
            return img.height, img.width
    except SourceError:
        raise
    except IMAGE_ERRORS as e:
        raise SourceError(f"{where} cannot be read as an image ({type(e).__name__}: {e})") \
            from None


def read_image(source: Path | bytes, where: str) -> np.ndarray:
    """An image file or encoded bytes as HxWx3 uint8 RGB, refused above MAX_SOURCE_PIXELS."""
    try:
        with _open(source) as img:
            _check_size(img, where)
            return np.asarray(img.convert("RGB"))
    except SourceError:
        raise
    except IMAGE_ERRORS as e:
        raise SourceError(f"{where} cannot be read as an image ({type(e).__name__}: {e})") \
            from None


__all__ = [
    "MAX_SOURCE_PIXELS",
    "check_member_name",
    "expect",
    "finite_number",
    "image_size",
    "inside_source",
    "parse_json",
    "read_image",
    "read_text",
]
