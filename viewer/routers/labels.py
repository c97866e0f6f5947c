"""Labels: read a run's behavioral-mode labels, apply an edit made on a named version, undo."""

from __future__ import annotations

from fastapi import APIRouter, HTTPException

from multinet.labels import (
    LabelEdit,
    LabelFormatError,
    Labels,
    StaleLabelsError,
    apply_edit,
    undo_edit,
)
from viewer.deps import RunDep
from viewer.routers.runs import NOT_FOUND, segments
from viewer.schemas import ErrorPublic, LabelEditIn, LabelEditPublic, LabelsPublic, LabelUndoIn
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
        edits=[
            LabelEditPublic(
                start=e.start, stop=e.stop, mode=_name(names, e.mode), made_on=e.made_on, at=e.at
            )
            for e in labels.edits
            if isinstance(e, LabelEdit)  # frame marks (review, exclusion) are not mode edits
        ],
        segments=segments(effective, names),
        folded_edits=labels.folded,
    )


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
    try:
        labels = apply_edit(
            entry.run, edit.start, edit.stop, names.index(edit.mode), version=edit.version
        )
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
