"""What is wrong with an input file, as a person can act on it: the field (a dotted YAML path),
the value and the rule it breaks.  Every loader of :mod:`planning` (the mission, its site, a
GeoJSON site) and the GCS's fleet file raise :class:`MissionError`."""

from __future__ import annotations

from typing import Any

from pydantic import BaseModel


class MissionProblem(BaseModel):
    """One thing wrong with a mission: where (dotted YAML path), what value, which rule."""

    field: str
    value: Any = None
    rule: str

    def __str__(self) -> str:
        return f"{self.field}: {self.rule}" if self.value is None else f"{self.field}: {self.value!r}: {self.rule}"


class MissionError(ValueError):
    """An input file that cannot be flown as written; ``problems`` lists every reason.

    ``kind`` names what the file is ("mission", "fleet file", ...): one problem is said on one
    line, several one per line under a header."""

    def __init__(self, source: str, problems: list[MissionProblem], kind: str = "mission"):
        self.source = source
        self.problems = problems
        self.kind = kind
        if len(problems) == 1:
            super().__init__(f"{source}: invalid {kind}: {problems[0]}")
        else:
            lines = "\n".join(f"  - {p}" for p in problems)
            super().__init__(f"{source}: invalid {kind} ({len(problems)} problems):\n{lines}")
