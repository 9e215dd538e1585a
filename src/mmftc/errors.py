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
