"""The runs list filtered, searched and sorted: what GET /runs answers for its query.

Over the summaries the list already holds (RunPublic), so a filter costs microseconds a run;
the page asks the API rather than filtering 500 rows itself, and CLI-free tests can ask too.
An unreadable run is kept by a search that matches its name and sorts last.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

from viewer.schemas import RunPublic

SortKey = Literal["name", "created", "duration", "autonomy", "corrections", "frames"]


@dataclass(frozen=True)
class RunQuery:
    """What a person asked the list for; every field left None asks nothing."""

    q: str | None = None  # words, all of which must appear in name, condition, source or id
    mode: str | None = None  # runs with some time in this behavioral mode
    condition: str | None = None  # exactly, e.g. "night-wet"
    source: str | None = None  # contained in the source, e.g. "sim", "donkeycar", "rosbag"
    expert: bool | None = None  # True: expert driving only (no autonomy); False: with autonomy
    autonomy_min: float | None = None  # runs with no autonomy (expert only) are then left out
    autonomy_max: float | None = None
    created_from: str | None = None  # ISO date or time: created >= it
    created_to: str | None = None  # created < the day after it (a date means the whole day)
    sort: SortKey = "name"
    descending: bool = False


def _text(r: RunPublic) -> str:
    return " ".join((r.name, r.condition, r.source, r.run_id, r.error or "")).lower()


def keep(r: RunPublic, q: RunQuery) -> bool:
    """Does run `r` answer query `q`?"""
    if q.q and not all(w in _text(r) for w in q.q.lower().split()):
        return False
    if r.error:  # an unreadable run has no modes, condition or date: only the search keeps it
        return not any((q.mode, q.condition, q.source, q.expert is not None,
                        q.autonomy_min is not None,
                        q.autonomy_max is not None, q.created_from, q.created_to))
    if q.mode and r.mode_seconds.get(q.mode, 0.0) <= 0:
        return False
    if q.condition and r.condition != q.condition:
        return False
    if q.source and q.source.lower() not in r.source.lower():
        return False
    if q.expert is not None and (r.autonomy is None) != q.expert:
        return False
    if q.autonomy_min is not None and (r.autonomy is None or r.autonomy < q.autonomy_min):
        return False
    if q.autonomy_max is not None and (r.autonomy is None or r.autonomy > q.autonomy_max):
        return False
    if q.created_from and r.created < q.created_from:
        return False
    # "2019-08-19" must keep "2019-08-19T08:39:00+00:00": compare up to the bound's length
    return not (q.created_to and r.created[: len(q.created_to)] > q.created_to)


def _key(r: RunPublic, sort: SortKey) -> tuple:
    value = {
        "name": r.name.lower(),
        "created": r.created,
        "duration": r.duration_s,
        "autonomy": r.autonomy,  # None (expert only) is never sorted: _unranked puts it last
        "corrections": r.corrections,
        "frames": r.frames,
    }[sort]
    return (value, r.name)


def select(runs: list[RunPublic], q: RunQuery) -> list[RunPublic]:
    """The runs that answer `q`, sorted; unreadable ones last whatever the order."""
    kept = [r for r in runs if keep(r, q)]
    readable = [r for r in kept if not r.error]
    ranked = [r for r in readable if not _unranked(r, q.sort)]
    good = sorted(ranked, key=lambda r: _key(r, q.sort), reverse=q.descending)
    unranked = sorted((r for r in readable if _unranked(r, q.sort)), key=lambda r: r.name)
    return good + unranked + [r for r in kept if r.error]


def _unranked(r: RunPublic, sort: SortKey) -> bool:
    """A run that has no value for the order: an expert-only run has no autonomy (not 0 %), so
    "lowest autonomy first" lists it after every run a network drove, in either direction."""
    return sort == "autonomy" and r.autonomy is None
