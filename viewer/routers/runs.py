"""Runs: the list with summaries, one run's info, its signals as arrays, its frames as JPEG."""

from __future__ import annotations

from typing import Annotated, Literal

from fastapi import APIRouter, Depends, Header, HTTPException, Path, Query, Response

from multinet.modes import to_segments
from multinet.run_signals import recorded_speed
from viewer.deps import RunDep, ServicesDep, StoreDep, open_run
from viewer.run_filter import RunQuery, SortKey, select
from viewer.run_list import run_public
from viewer.schemas import (
    MAX_FRAME,
    Camera,
    ErrorPublic,
    RunDetailPublic,
    RunPublic,
    SegmentPublic,
    SignalsPublic,
)
from viewer.store import OpenRun

router = APIRouter(prefix="/runs", tags=["runs"])
NOT_FOUND = {404: {"model": ErrorPublic, "description": "unknown run"}}
UNREADABLE = {422: {"model": ErrorPublic, "description": "the run file cannot be read"}}
IMMUTABLE = "public, max-age=31536000, immutable"  # a run file never changes once written


def segments(values, names: tuple[str, ...]) -> list[SegmentPublic]:
    def name(v: int) -> str:
        return names[v] if v < len(names) else str(v)

    return [
        SegmentPublic(start=s.start, stop=s.stop, mode=name(s.value)) for s in to_segments(values)
    ]


Text = Annotated[str | None, Query(max_length=128)]


def run_query(
    q: Annotated[str | None, Query(max_length=200, description="words to find in name, "
                                   "condition, source or run id (all of them)")] = None,
    mode: Text = None,
    condition: Text = None,
    source: Text = None,
    expert: Annotated[bool | None, Query(description="true: expert driving only; false: runs "
                                         "with autonomy")] = None,
    autonomy_min: Annotated[float | None, Query(ge=0, le=100)] = None,
    autonomy_max: Annotated[float | None, Query(ge=0, le=100)] = None,
    created_from: Annotated[str | None, Query(max_length=32, examples=["2019-08-01"])] = None,
    created_to: Annotated[str | None, Query(max_length=32, examples=["2019-08-31"])] = None,
    sort: SortKey = "name",
    order: Literal["asc", "desc"] = "asc",
) -> RunQuery:
    return RunQuery(q, mode, condition, source, expert, autonomy_min, autonomy_max, created_from,
                    created_to, sort, order == "desc")


@router.get("", response_model=list[RunPublic])
def read_runs(services: ServicesDep,
              query: Annotated[RunQuery, Depends(run_query)]) -> list[RunPublic]:
    """The runs of the workspace with their summaries (effective labels), filtered, searched
    and sorted as asked (all of them, by name, when nothing is); unreadable ones say why."""
    return select(services.run_list.all(), query)


@router.get(
    "/{name}/thumbnail",
    response_class=Response,
    responses={200: {"content": {"image/jpeg": {}}, "description": "a small JPEG"},
               **NOT_FOUND, **UNREADABLE},
)
def read_thumbnail(entry: RunDep, services: ServicesDep) -> Response:
    """The run's middle frame, 84 pixels wide, for the runs list; cached, and cacheable."""
    try:
        data = services.thumbnails.get(entry)
    except (OSError, KeyError, ValueError) as e:  # RunFormatError is a ValueError
        raise HTTPException(422, f"run {entry.name!r} has no thumbnail: {e}") from None
    return Response(content=data, media_type="image/jpeg",
                    headers={"Cache-Control": "private, max-age=86400",
                             "ETag": f'"{entry.run.run_id}-thumbnail"'})


@router.get("/{name}", response_model=RunDetailPublic, responses={**NOT_FOUND, **UNREADABLE})
def read_run(entry: RunDep) -> RunDetailPublic:
    """One run: summary, attributes, behavioral (effective) and operation segments."""
    run, state = entry.run, _label_state(entry)
    datasets = _extra_datasets(entry)
    return RunDetailPublic(
        **run_public(entry).model_dump(),
        attrs=run.attrs,
        encoding=run.encoding,
        behavioral_names=list(run.behavioral_names),
        operation_names=list(run.operation_names),
        behavioral_segments=segments(state.behavioral, run.behavioral_names),
        operation_segments=segments(run.operation, run.operation_names),
        datasets=datasets,
    )


def _extra_datasets(entry: OpenRun) -> list[str]:
    """Datasets beyond the required ones (world geometry, GPS, IMU), by name."""
    import h5py

    found: list[str] = []

    def visit(name: str, obj: object) -> None:
        if isinstance(obj, h5py.Dataset) and name.split("/", 1)[0] not in (
            "camera",
            "control",
            "mode",
        ):
            found.append(name)

    with h5py.File(entry.path, "r") as f:
        f.visititems(visit)
    return found


def _label_state(entry: OpenRun):
    try:
        return entry.label_state()
    except ValueError as e:  # LabelFormatError: a damaged sidecar
        raise HTTPException(422, f"the labels of run {entry.name!r} cannot be read: {e}") from None


@router.get("/{name}/signals", response_model=SignalsPublic, responses={**NOT_FOUND, **UNREADABLE})
def read_signals(entry: RunDep) -> SignalsPublic:
    """Whole signals as arrays, one value per frame; `behavioral` has the label edits applied."""
    run, state = entry.run, _label_state(entry)
    return SignalsPublic(
        timestamps=run.timestamps.tolist(),
        steer=run.steer.tolist(),
        motor=run.motor.tolist(),
        behavioral=state.behavioral.tolist(),
        recorded_behavioral=run.behavioral.tolist(),
        operation=run.operation.tolist(),
        behavioral_names=list(run.behavioral_names),
        operation_names=list(run.operation_names),
        labels_version=state.labels.version,
        speed=_speed(entry),
    )


def _speed(entry: OpenRun) -> list[float] | None:
    """The recorded speed (m/s) as the core reads it: a stranger's `/sim/speed` of the wrong
    shape or dtype is no speed (null), never a 500."""
    speed = recorded_speed(entry.run)
    return None if speed is None else speed.tolist()


@router.get(
    "/{name}/frames/{index}",
    response_class=Response,
    responses={
        200: {"content": {"image/jpeg": {}}, "description": "the frame as JPEG"},
        304: {"description": "not modified (If-None-Match matched)"},
        **NOT_FOUND,
        **UNREADABLE,
    },
)
def read_frame(
    name: Annotated[str, Path(max_length=128)],
    index: Annotated[int, Path(ge=-MAX_FRAME, le=MAX_FRAME)],
    store: StoreDep,
    camera: Camera = "left",
    if_none_match: Annotated[str | None, Header()] = None,
) -> Response:
    """One camera frame as stored (JPEG, not re-encoded), cacheable forever.

    A plain `def`, so it runs on the thread pool: the read is ~15 us for a stored JPEG, but
    opening a run, loading its offsets or encoding a raw frame is file and CPU work that must
    not hold the event loop (and with it `/health` and every other request).
    """
    entry = open_run(store, name)
    n = len(entry.run)
    if not 0 <= index < n:
        raise HTTPException(404, f"frame {index} out of range: run {name!r} has frames 0..{n - 1}")
    etag = f'"{entry.run.run_id}-{index}-{camera}"'
    headers = {"ETag": etag, "Cache-Control": IMMUTABLE}
    if if_none_match is not None and etag in (t.strip() for t in if_none_match.split(",")):
        return Response(status_code=304, headers=headers)
    try:
        data = entry.run.jpeg(index, camera)
    except (OSError, KeyError, ValueError) as e:  # RunFormatError is a ValueError
        raise HTTPException(422, f"frame {index} of run {name!r} cannot be read: {e}") from None
    return Response(content=data, media_type="image/jpeg", headers=headers)
