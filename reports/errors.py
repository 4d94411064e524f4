"""The one error the reports raise on bad input: a campaign directory or baseline that cannot be
read, named with the field and what is wrong (the command line prints it on one line)."""

from __future__ import annotations


class ReportError(ValueError):
    def __init__(self, field: str, problem: str, source: str | None = None) -> None:
        self.field, self.problem, self.source = field, problem, source
        prefix = f"{source}: " if source else ""
        super().__init__(f"{prefix}{field}: {problem}")
