"""Import from the page: complete a path under the user's home, preview `--list`'s mapping.

The import itself is a job (`POST /jobs` with kind `import`, viewer/import_job.py); these two
read only: which entries a path box can complete to, and what an import of one would map.
"""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, HTTPException, Query
from fastapi.concurrency import run_in_threadpool

from viewer.import_sources import SOURCES, ImportSourceError, browse, preview
from viewer.schemas import ErrorPublic, ImportBrowsePublic, ImportPreviewPublic

router = APIRouter(prefix="/import", tags=["import"])
REFUSED = {422: {"model": ErrorPublic, "description": "outside home, missing, not importable"}}
PathText = Annotated[str, Query(max_length=1024, description="a path under ~, e.g. ~/data/tub")]


@router.get("/browse", response_model=ImportBrowsePublic, responses=REFUSED)
def read_browse(path: PathText = "~/") -> ImportBrowsePublic:
    """The entries a path box completes to: the folder's names that start with the last part."""
    try:
        return ImportBrowsePublic(**browse(path))
    except ImportSourceError as e:
        raise HTTPException(422, str(e)) from None


@router.get("/preview", response_model=ImportPreviewPublic, responses=REFUSED)
async def read_preview(path: PathText, source: Annotated[str | None, Query()] = None
                       ) -> ImportPreviewPublic:
    """`import SOURCE --list PATH`: the topics or features, and the map with its ranges."""
    if source is not None and source not in SOURCES:
        raise HTTPException(422, f"source must be one of {', '.join(SOURCES)}")
    try:  # reading a bag or dataset takes a while: off the event loop
        return ImportPreviewPublic(**await run_in_threadpool(preview, source, path))
    except ImportSourceError as e:
        raise HTTPException(422, str(e)) from None
