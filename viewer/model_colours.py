"""A model's colour for life: chosen once, when the workspace first sees the model, and kept.

A colour that follows a model's place among sorted names moves whenever a model is added (one
more training turned multinet-sample from purple to orange). So the workspace keeps a small
book, `models/colours.json` (`{"version": 1, "colours": {name: "#rrggbb"}}`), written
atomically under a lock (server threads, jobs and the CLI may meet); the page (through the API),
Rerun and viser all read it. `viewer.palette` still decides the set: a new model takes the first
palette colour no listed model holds (else the least held), and a book entry whose colour is
not the palette's is chosen again. The book is untrusted data: bounded size, checked entries, a
symbolic link refused (the colours are then chosen for the call only and nothing is written).
"""

from __future__ import annotations

import fcntl
import json
import logging
import os
import threading
from collections.abc import Iterable
from pathlib import Path

from multinet.checkpoints import write_atomic
from multinet.links import LinkError, open_lock, refuse_link
from viewer.palette import MODELS

log = logging.getLogger(__name__)

BOOK = "colours.json"
LOCK = ".colours.lock"
MAX_BYTES = 1 << 20  # a book of ~20 000 models; a larger file is not ours
MAX_NAME = 128
_threads = threading.Lock()


def read_book(folder: Path) -> dict[str, str]:
    """The stored colours of `folder`'s book: only well-formed entries in the palette's set."""
    path = Path(folder) / BOOK
    try:
        refuse_link(path, "model colour book")
        if not path.is_file() or path.stat().st_size > MAX_BYTES:
            return {}
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError, LinkError) as e:
        log.warning("%s: unreadable, model colours are chosen again (%s)", path, e)
        return {}
    colours = data.get("colours") if isinstance(data, dict) else None
    if not isinstance(colours, dict):
        return {}
    return {k: v for k, v in colours.items()
            if isinstance(k, str) and 0 < len(k) <= MAX_NAME and v in MODELS}


def choose(book: dict[str, str], names: Iterable[str]) -> dict[str, str]:
    """`book` with a colour for every name it lacks (sorted names, so one call is repeatable):
    the first palette colour no present model holds, else the least held one."""
    present = set(names)
    out = dict(book)
    held = [c for n, c in out.items() if n in present]
    for name in sorted(present - set(out)):
        counts = [held.count(c) for c in MODELS]
        out[name] = MODELS[counts.index(min(counts))]
        held.append(out[name])
    return out


def model_colours(folder: Path, names: Iterable[str]) -> dict[str, str]:
    """Each named model's colour for life; a model the book lacks gets one and the book keeps it.

    `folder` is the workspace's models/; the answer holds exactly `names`."""
    wanted = sorted(set(names))
    folder = Path(folder)
    book = read_book(folder)
    if all(n in book for n in wanted):
        return {n: book[n] for n in wanted}
    with _threads:
        try:
            fd = open_lock(folder / LOCK, "model colour lock")
        except (OSError, LinkError) as e:
            log.warning("model colours are not kept: %s", e)
            return {n: c for n, c in choose(book, wanted).items() if n in wanted}
        try:
            fcntl.flock(fd, fcntl.LOCK_EX)
            book = read_book(folder)  # another process may have written it meanwhile
            full = choose(book, wanted)
            if full != book:
                _write(folder / BOOK, full)
        finally:
            os.close(fd)
    return {n: full[n] for n in wanted}


def _write(path: Path, book: dict[str, str]) -> None:
    try:
        refuse_link(path, "model colour book")
        body = {"version": 1, "colours": dict(sorted(book.items()))}
        write_atomic(path, (json.dumps(body, indent=1) + "\n").encode())
    except (OSError, LinkError) as e:  # a read-only workspace: the colours hold for this call
        log.warning("model colours are not kept: %s", e)


__all__ = ["BOOK", "choose", "model_colours", "read_book"]
