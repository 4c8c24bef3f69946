"""The lessons over REST: ``GET /lessons`` (the list) and ``GET /lessons/{name}`` (one, with its steps).

Lessons are validated data files (``assets/lessons/*.yaml``, :mod:`dvs_core.lessons`); a file that
fails validation is listed with its error instead of breaking the list.
"""

# no `from __future__ import annotations`: FastAPI reads the response models' annotations

from typing import TYPE_CHECKING, Literal

from fastapi import APIRouter, HTTPException
from pydantic import BaseModel, Field

from dvs_core.lessons import Lesson, list_lessons, load_lesson

from .schemas import documented

TAG = "lessons"
if TYPE_CHECKING:  # the checker sees a name; pydantic and the OpenAPI see the shipped set
    LessonName = str
else:
    LessonName = Literal[tuple(list_lessons())]  # the shipped set: a name, never a path


class LessonInfo(BaseModel):
    name: str
    title: str = ""
    summary: str = ""
    scenario: str = ""
    steps: int = 0
    comparisons: int = Field(0, description="steps that start a side-by-side comparison")
    error: str = Field("", description="why the file failed validation (then it cannot be used)")


def _info(name: str) -> LessonInfo:
    try:
        lesson = load_lesson(name)
    except ValueError as exc:
        return LessonInfo(name=name, error=str(exc))
    compares = sum(1 for s in lesson.steps if s.action is not None and s.action.kind == "compare")
    return LessonInfo(
        name=name,
        title=lesson.title,
        summary=lesson.summary,
        scenario=lesson.scenario,
        steps=len(lesson.steps),
        comparisons=compares,
    )


def lessons_router() -> APIRouter:
    router = APIRouter(prefix="/lessons", tags=[TAG])

    @router.get("", summary="the guided experiments (title, scenario, steps)", responses=documented())
    def all_lessons() -> list[LessonInfo]:
        return [_info(name) for name in list_lessons()]

    @router.get(
        "/{name}",
        summary="one lesson: its scenario, overrides and steps (text and action)",
        responses=documented(409, 422),
    )
    def one_lesson(name: LessonName) -> Lesson:
        try:
            return load_lesson(name)
        except ValueError as exc:  # a shipped file that fails validation (the tests keep them valid)
            raise HTTPException(409, detail=f"lesson {name!r} is invalid: {exc}") from exc

    return router
