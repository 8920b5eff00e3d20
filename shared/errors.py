"""The one error type raised by every decoder of the contract."""

from __future__ import annotations


class DecodeError(ValueError):
    """A payload failed validation. ``field`` names where (dotted path), ``value`` shows what was found."""

    def __init__(self, field: str, problem: str, value: object = None):
        self.field = field
        self.problem = problem
        self.value = value
        shown = _short(value)
        super().__init__(f"{field}: {problem}" + (f" (got {shown})" if shown is not None else ""))


def _short(value: object, limit: int = 80) -> str | None:
    if value is None:
        return None
    text = repr(value)
    return text if len(text) <= limit else text[: limit - 3] + "..."
