"""Labels: read a run's behavioral-mode labels and frame marks (exclusions, reviews), apply an
edit made on a named version, undo the latest edit of any kind."""

from __future__ import annotations

from collections.abc import Callable

from fastapi import APIRouter, HTTPException

from multinet.frame_marks import ExcludeEdit, MarkEdit, ReviewEdit
from multinet.labels import (
    LabelEdit,
    LabelFormatError,
    Labels,
    StaleLabelsError,
    apply_edit,
    exclude_frames,
    include_frames,
    review_frames,
    undo_edit,
)
from viewer.deps import RunDep
from viewer.routers.runs import NOT_FOUND, segments
from viewer.schemas import (
    ErrorPublic,
    ExclusionIn,
    ExclusionPublic,
    FrameRangePublic,
    LabelEditIn,
    LabelEditPublic,
    LabelsPublic,
    LabelUndoIn,
    ReviewIn,
)
from viewer.store import OpenRun

router = APIRouter(prefix="/runs/{name}/labels", tags=["labels"])
CONFLICT = {409: {"model": ErrorPublic, "description": "stale version or nothing to undo"}}
BAD_EDIT = {422: {"model": ErrorPublic, "description": "bad range or mode, or unreadable labels"}}


def labels_public(entry: OpenRun, labels: Labels | None = None) -> LabelsPublic:
    """The labels as the page shows them; `labels` (just written) avoids a re-read race."""
    run = entry.run
    if labels is None:
        labels = entry.label_state().labels
    names = run.behavioral_names
    effective = labels.apply_to(run.behavioral)
    return LabelsPublic(
        run=entry.name,
        version=labels.version,
        frames=labels.n_frames,
        edits=[_edit_public(e, names) for e in labels.edits],
        segments=segments(effective, names),
        folded_edits=labels.folded,
        exclusions=[ExclusionPublic(start=a, stop=b, reason=r) for a, b, r in labels.exclusions()],
        reviewed=[FrameRangePublic(start=a, stop=b) for a, b in labels.reviewed_ranges()],
    )


def _edit_public(e: LabelEdit | MarkEdit, names: tuple[str, ...]) -> LabelEditPublic:
    """One edit of any kind as the page lists it."""
    common = {"start": e.start, "stop": e.stop, "made_on": e.made_on, "at": e.at}
    if isinstance(e, LabelEdit):
        return LabelEditPublic(kind="mode", mode=_name(names, e.mode), **common)
    if isinstance(e, ExcludeEdit):
        return LabelEditPublic(kind=e.kind, reason=e.reason, **common)
    if isinstance(e, ReviewEdit):
        return LabelEditPublic(kind=e.kind, reviewed=e.reviewed, **common)
    return LabelEditPublic(kind=e.kind, **common)


def _name(names: tuple[str, ...], mode: int) -> str:
    return names[mode] if 0 <= mode < len(names) else str(mode)


@router.get("", response_model=LabelsPublic, responses={**NOT_FOUND, **BAD_EDIT})
def read_labels(entry: RunDep) -> LabelsPublic:
    """The current labels: version, the edits in order, the effective segments."""
    try:
        return labels_public(entry)
    except LabelFormatError as e:
        raise HTTPException(422, str(e)) from None


@router.post("/edits", response_model=LabelsPublic, responses={**NOT_FOUND, **CONFLICT, **BAD_EDIT})
def create_label_edit(entry: RunDep, edit: LabelEditIn) -> LabelsPublic:
    """Set frames [start, stop) to a behavioral mode, if the labels are still at `version`."""
    names = entry.run.behavioral_names
    if edit.mode not in names:
        raise HTTPException(
            422, f"unknown behavioral mode {edit.mode!r}; choose one of {', '.join(names)}"
        )
    mode = names.index(edit.mode)
    return _saved(entry, lambda: apply_edit(entry.run, edit.start, edit.stop, mode,
                                            version=edit.version))


@router.post("/exclusions", response_model=LabelsPublic,
             responses={**NOT_FOUND, **CONFLICT, **BAD_EDIT})
def create_exclusion(entry: RunDep, edit: ExclusionIn) -> LabelsPublic:
    """Exclude frames [start, stop) from training and evaluation (with `include`: take them
    back), if the labels are still at `version`; undone by /undo like any edit."""
    if edit.include:
        return _saved(entry, lambda: include_frames(entry.run, edit.start, edit.stop,
                                                    version=edit.version))
    return _saved(entry, lambda: exclude_frames(entry.run, edit.start, edit.stop, edit.reason,
                                                version=edit.version))


@router.post("/reviews", response_model=LabelsPublic,
             responses={**NOT_FOUND, **CONFLICT, **BAD_EDIT})
def create_review(entry: RunDep, edit: ReviewIn) -> LabelsPublic:
    """Mark moments [start, stop) reviewed (or not), if the labels are still at `version`."""
    return _saved(entry, lambda: review_frames(entry.run, edit.start, edit.stop, edit.reviewed,
                                               version=edit.version))


def _saved(entry: RunDep, save: Callable[[], Labels]) -> LabelsPublic:
    """Run one save: 409 when stale, 422 with the reason for a bad range or unreadable labels."""
    try:
        labels = save()
    except StaleLabelsError as e:
        raise HTTPException(409, str(e)) from None
    except ValueError as e:  # includes LabelFormatError
        raise HTTPException(422, str(e)) from None
    return labels_public(entry, labels)


@router.post("/undo", response_model=LabelsPublic, responses={**NOT_FOUND, **CONFLICT, **BAD_EDIT})
def undo_label_edit(entry: RunDep, undo: LabelUndoIn) -> LabelsPublic:
    """Take back the latest edit, if the labels are still at `version`."""
    try:
        labels = undo_edit(entry.run, version=undo.version)
    except StaleLabelsError as e:
        raise HTTPException(409, str(e)) from None
    except LabelFormatError as e:
        raise HTTPException(422, str(e)) from None
    except ValueError as e:  # nothing to undo
        raise HTTPException(409, str(e)) from None
    return labels_public(entry, labels)
