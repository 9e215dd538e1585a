"""Errors a user can cause, with messages meant to be read by a person."""

from __future__ import annotations

import difflib
from collections.abc import Iterable


class UserInputError(ValueError):
    """Bad input from a user (a file, a name, a number); the CLI prints it and exits 2."""


class UnknownNameError(UserInputError, KeyError):
    """A name that is not registered; the message lists the known ones and the closest match."""

    def __init__(self, kind: str, name: str, known: Iterable[str]):
        known = list(known)
        close = difflib.get_close_matches(str(name), known, n=1)
        hint = f" (did you mean {close[0]!r}?)" if close else ""
        msg = f"unknown {kind} {name!r}{hint}; known: {', '.join(known)}"
        super().__init__(msg)
        self.kind, self.name, self.known = kind, name, known

    def __str__(self) -> str:  # KeyError would quote the message
        return self.args[0]


def format_validation_error(error, source: str, what: str) -> str:
    """One line from a pydantic ``ValidationError``: each problem as ``path: message (got value)``,
    prefixed with the file and what it is (``"<file>: invalid scenario: ..."``)."""
    parts = []
    for err in error.errors():
        loc = ".".join(str(p) for p in err["loc"]) or "(top level)"
        msg = "is not a known field" if err["type"] == "extra_forbidden" else err["msg"]
        if msg.startswith("Value error, "):
            msg = msg[len("Value error, "):]
        inp = err.get("input")
        shown = "" if err["type"] == "missing" or isinstance(inp, dict) else f" (got {_short_repr(inp)})"
        parts.append(f"{loc}: {msg}{shown}")
    if len(parts) > 5:
        parts = parts[:5] + [f"and {len(parts) - 5} more"]
    return f"{source}: invalid {what}: " + "; ".join(parts)


def _short_repr(value, limit: int = 60) -> str:
    """``repr(value)`` cut to ``limit`` characters (a deep or long value stays one short line)."""
    try:
        text = repr(value)
    except RecursionError:
        text = f"<a deeply nested {type(value).__name__}>"
    text = text.replace("\n", " ")
    return text if len(text) <= limit else text[:limit - 3] + "..."
