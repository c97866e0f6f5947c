"""Reading an untrusted HDF5 file without letting it reach outside itself or exhaust the reader.

Every data file is a stranger's file. HDF5 can make a dataset read bytes from another file
(external storage, external links, virtual datasets), hide a second file in front of itself (a
user block), alias or loop its own tree (soft links, hard-link cycles), declare sizes it does not
hold (a 10^12-element chunked dataset costs a few bytes on disk) and carry attributes that are
bombs for a JSON parser (`"[" * 100000`). This module finds those before anything is read:

- `outside_references(f)` walks the file with links *not* followed and names every object whose
  storage or link leaves the file, plus chunks too large to decompress safely;
- `read_attr(attrs, name)` reads one attribute with a size limit;
- `parse_json(text)` parses JSON text with a size and a nesting-depth limit, never recursing
  deeper than the limit (CPython's parser raises RecursionError, or worse, on deep nesting).

It knows nothing of the run format; `multinet.run_layout` applies it to runs.
"""

from __future__ import annotations

import json
from typing import Any

import h5py
import numpy as np
from h5py import h5d, h5g, h5l, h5o

MAX_OBJECTS = 10_000  # links walked; a run holds about 15, a run with extras a few dozen
MAX_CHUNK_BYTES = 64 << 20  # one chunk decompressed: bounds a compression bomb per read
MAX_ATTR_BYTES = 1 << 20  # one attribute, as stored, and as text once read
MAX_ATTR_ELEMENTS = 4096  # an attribute array holds a few numbers (camera parameters), not data
MAX_JSON_DEPTH = 32  # a labels or parameter object nests 3 or 4 deep


class UnsafeFileError(ValueError):
    """An HDF5 object or attribute that a reader must not follow or read; the message says which."""


class InvalidJsonError(UnsafeFileError):
    """Text within the limits that is not JSON: callers may keep it as text."""


def outside_references(f: h5py.File, *, max_objects: int = MAX_OBJECTS) -> list[str]:
    """Every link and dataset of `f` that reads outside the file, in one line each.

    Walks the tree with an explicit stack (no recursion, whatever the depth) and looks at each
    link before following it: only hard links are followed, each object once (hard links may
    form cycles). Soft links are refused too: a run file written by this project has none, and
    a soft link can make one required dataset stand for another. h5py's low-level API, because
    its Group and Dataset objects cost ~0.3 ms each to make and a run is opened often.
    """
    problems = []
    if f.userblock_size:
        problems.append(
            f"the file starts with a {f.userblock_size}-byte user block (bytes HDF5 ignores, "
            "which can hold another file); a run file has none"
        )
    seen = {f.id}
    stack: list[tuple[str, h5g.GroupID]] = [("", f.id)]
    count = 0
    while stack:
        prefix, gid = stack.pop()
        names: list[bytes] = []
        gid.links.iterate(names.append)  # the callback's None return continues the iteration
        for name in names:
            count += 1
            if count > max_objects:
                problems.append(f"more than {max_objects} objects in the file; not walking further")
                return problems
            path = f"{prefix}/{name.decode('utf-8', 'replace')}"
            found = _link_problem(gid, name, path)
            if found is not None:
                problems.append(found)
                continue
            oid = h5o.open(gid, name)
            if oid in seen:
                continue
            seen.add(oid)
            if isinstance(oid, h5g.GroupID):
                stack.append((path, oid))
            elif isinstance(oid, h5d.DatasetID):
                problems += dataset_problems(oid, path)
    return problems


def _link_problem(gid: h5g.GroupID, name: bytes, path: str) -> str | None:
    try:
        kind = gid.links.get_info(name).type
        target = gid.links.get_val(name) if kind != h5l.TYPE_HARD else None
    except (TypeError, KeyError, OSError, RuntimeError, ValueError) as e:  # user-defined links
        return f"{path}: a link of a kind this reader does not follow ({e})"
    if kind == h5l.TYPE_EXTERNAL:
        filename, obj = (t.decode("utf-8", "replace") for t in target)
        return f"{path}: an external link to {filename!r}:{obj}; a run file must hold its own data"
    if kind == h5l.TYPE_SOFT:
        return (
            f"{path}: a soft link to {target.decode('utf-8', 'replace')}; "
            "a run file holds only hard links"
        )
    if kind != h5l.TYPE_HARD:
        return f"{path}: a link of a kind this reader does not follow (class {kind})"
    return None


def dataset_problems(dsid: h5d.DatasetID, path: str) -> list[str]:
    """Storage that leaves the file (external, virtual) or chunks too large to decompress."""
    plist = dsid.get_create_plist()
    layout = plist.get_layout()
    problems = []
    if plist.get_external_count():
        files = ", ".join(
            repr(plist.get_external(i)[0].decode("utf-8", "replace"))
            for i in range(min(plist.get_external_count(), 3))
        )
        problems.append(
            f"{path}: stored in other files ({files}); a run file must hold its own data"
        )
    if layout == h5d.VIRTUAL:
        problems.append(
            f"{path}: a virtual dataset (its data is mapped from other datasets or files); "
            "a run file must hold its own data"
        )
    if layout == h5d.CHUNKED:
        chunk_bytes = int(np.prod(plist.get_chunk(), dtype=np.float64)) * dsid.get_type().get_size()
        if chunk_bytes > MAX_CHUNK_BYTES:
            problems.append(
                f"{path}: chunks of {chunk_bytes} bytes, more than the {MAX_CHUNK_BYTES} "
                "a reader decompresses at once"
            )
    return problems


def read_attr(attrs: h5py.AttributeManager, name: str, *, max_bytes: int = MAX_ATTR_BYTES) -> Any:
    """One attribute as a Python value (str, number, list), refused when it is too large.

    Bytes become text (UTF-8); numpy scalars and small arrays become Python numbers and lists.
    JSON text stays text: `parse_json` decides.
    """
    try:
        aid = attrs.get_id(name)  # a missing name raises KeyError, as attrs[name] does
    except (OSError, RuntimeError, ValueError) as e:
        raise UnsafeFileError(f"attribute {name!r} cannot be read ({e})") from None
    elements = int(np.prod(aid.shape, dtype=np.float64)) if aid.shape else 1
    if aid.get_storage_size() > max_bytes or elements > MAX_ATTR_ELEMENTS:
        raise UnsafeFileError(
            f"attribute {name!r} is too large ({aid.get_storage_size()} bytes, {elements} "
            f"elements; at most {max_bytes} bytes and {MAX_ATTR_ELEMENTS} elements)"
        )
    try:
        value = attrs[name]
    except (OSError, RuntimeError, ValueError, TypeError) as e:
        raise UnsafeFileError(f"attribute {name!r} cannot be read ({e})") from None
    if isinstance(value, bytes):
        value = value.decode("utf-8", errors="replace")
    if isinstance(value, str) and len(value) > max_bytes:  # variable-length text: known only now
        raise UnsafeFileError(f"attribute {name!r} holds {len(value)} characters, over {max_bytes}")
    if isinstance(value, np.ndarray):
        return [_plain(v) for v in value.tolist()]
    return _plain(value.item() if isinstance(value, np.generic) else value)


def _plain(value: Any) -> Any:
    """A value JSON can carry: text, numbers and booleans as they are; bytes decoded; anything
    else (object references, compound records) as its short repr, never as an object."""
    if isinstance(value, bytes):
        return value.decode("utf-8", "replace")
    if value is None or isinstance(value, (str, int, float, bool)):
        return value
    text = repr(value)
    return text if len(text) <= 200 else f"{text[:200]}..."


def json_depth(text: str, limit: int | None = None) -> int:
    """How deep brackets nest in JSON text, strings skipped; one pass, no recursion.

    With `limit`, the scan stops as soon as the depth exceeds it (the result is then
    `limit + 1`). A single loop over the characters, tracking whether it is inside a string and
    whether the last character was an escape: linear whatever the text (a regex skipping
    strings took quadratic time on an unclosed one, 1 s for 16 KB of `\\"`).
    """
    depth = peak = 0
    in_string = escaped = False
    for ch in text:
        if in_string:
            if escaped:
                escaped = False
            elif ch == "\\":
                escaped = True
            elif ch == '"':
                in_string = False
        elif ch == '"':
            in_string = True
        elif ch == "[" or ch == "{":
            depth += 1
            if depth > peak:
                peak = depth
                if limit is not None and peak > limit:
                    break
        elif ch == "]" or ch == "}":
            depth -= 1
    return peak


def parse_json(
    text: str, *, what: str = "JSON text", max_chars: int = MAX_ATTR_BYTES,
    max_depth: int | None = MAX_JSON_DEPTH,
) -> Any:
    """JSON text parsed with limits; `UnsafeFileError` names `what` and the limit crossed.

    `max_depth=None` skips the depth scan (~90 ms per MB) where the caller checks the shape of
    what it gets anyway: the C parser then stops a bomb with a RecursionError, refused here.
    """
    if len(text) > max_chars:
        raise UnsafeFileError(f"{what}: {len(text)} characters of JSON, more than {max_chars}")
    if max_depth is not None and json_depth(text, max_depth) > max_depth:
        raise UnsafeFileError(f"{what}: JSON nested more than {max_depth} deep")
    try:
        return json.loads(text)
    except (ValueError, RecursionError) as e:
        raise InvalidJsonError(f"{what}: not valid JSON ({e})") from None


__all__ = [
    "MAX_CHUNK_BYTES",
    "MAX_JSON_DEPTH",
    "InvalidJsonError",
    "UnsafeFileError",
    "dataset_problems",
    "json_depth",
    "outside_references",
    "parse_json",
    "read_attr",
]
