"""Uploaded files: read within the upload bound (413 beyond it), and a study file as a
dependency that parses it (:func:`service.study.schema.parse_study_file`; 422 with each error's
field, through the app's DefinitionError handler).
"""

from __future__ import annotations

from typing import Annotated

from fastapi import Depends, File, HTTPException, UploadFile, status

from service.api.deps import SettingsDep
from service.study.schema import StudyDefinition, parse_study_file

__all__ = ["UploadedStudy", "read_upload", "uploaded_study"]


def read_upload(upload: UploadFile, limit: int) -> bytes:
    """The bytes of a (spooled) upload; 413 when it holds more than ``limit`` bytes.

    Synchronous, for the routes and dependencies FastAPI runs in its thread pool (parsing and
    validating a file are CPU work that must not block the event loop).
    """
    upload.file.seek(0)
    data = upload.file.read(limit + 1)
    if len(data) > limit:
        raise HTTPException(
            status.HTTP_413_CONTENT_TOO_LARGE,
            detail=f"file: larger than the upload bound of {limit} bytes "
            "(RAILQUAKE_MAX_UPLOAD_BYTES)",
        )
    return data


def uploaded_study(
    file: Annotated[UploadFile, File(description="a study file, .toml or .json")],
    settings: SettingsDep,
) -> StudyDefinition:
    """The study definition in the uploaded ``file`` (TOML or JSON, by its name or content)."""
    return parse_study_file(read_upload(file, settings.max_upload_bytes), file.filename)


#: a route parameter: the validated study of a multipart ``file`` field
UploadedStudy = Annotated[StudyDefinition, Depends(uploaded_study)]
