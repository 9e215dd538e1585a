"""Reading the files a user names (scenarios, campaign specs, mode sets, trajectories) safely.

A file named by a user must be a regular file (not a FIFO, a device or a folder; a symlink
is followed and its target checked), of at most ``MAX_FILE_BYTES``, in UTF-8, and, for TOML,
nested at most ``MAX_NESTING`` deep.  Anything else is a :class:`~mmftc.errors.UserInputError`
naming the file and what is allowed, checked before a byte is read, so a FIFO never blocks
and ``/dev/zero`` never fills the memory.
"""

from __future__ import annotations

import json
import math
import os
import stat
import tomllib
from pathlib import Path

from mmftc.errors import UserInputError

MAX_FILE_BYTES = 1_000_000
"""Largest scenario, campaign or mode set file read, bytes (the shipped ones are < 5 kB)."""
MAX_NESTING = 32
"""Deepest nesting of arrays and tables in a TOML file (the shipped ones nest 3 deep)."""


def read_user_bytes(path, what: str = "file", max_bytes: int = MAX_FILE_BYTES) -> bytes:
    """The bytes of a regular file of at most ``max_bytes``; anything else is a UserInputError."""
    if path is None or not isinstance(path, (str, os.PathLike)):
        raise TypeError(f"{what} path must be a str or a path, not {type(path).__name__}")
    p = Path(path)
    if str(path) == "":
        raise UserInputError(f"{what} file: the path is empty")
    try:
        # O_NONBLOCK: opening a FIFO does not wait for a writer; the fstat below then refuses it
        fd = os.open(p, os.O_RDONLY | getattr(os, "O_NONBLOCK", 0) | getattr(os, "O_CLOEXEC", 0))
    except OSError as e:
        raise UserInputError(f"cannot read {what} file {p}: {e.strerror}") from None
    try:
        st = os.fstat(fd)
        if not stat.S_ISREG(st.st_mode):
            kind = ("a folder" if stat.S_ISDIR(st.st_mode) else "a FIFO" if stat.S_ISFIFO(st.st_mode)
                    else "a device" if stat.S_ISCHR(st.st_mode) or stat.S_ISBLK(st.st_mode)
                    else "a socket" if stat.S_ISSOCK(st.st_mode) else "not a regular file")
            raise UserInputError(f"{what} file {p} is {kind}: it must be a regular file")
        if st.st_size > max_bytes:
            raise UserInputError(f"{what} file {p} has {st.st_size} bytes: at most {max_bytes} are allowed")
        os.set_blocking(fd, True)
        chunks, n = [], 0
        while True:
            b = os.read(fd, 65536)
            if not b:
                break
            n += len(b)
            if n > max_bytes:      # grew while we read it
                raise UserInputError(f"{what} file {p} has more than {max_bytes} bytes: at most {max_bytes} "
                                     "are allowed")
            chunks.append(b)
    except OSError as e:
        raise UserInputError(f"cannot read {what} file {p}: {e.strerror}") from None
    finally:
        os.close(fd)
    return b"".join(chunks)


def read_user_text(path, what: str = "file", max_bytes: int = MAX_FILE_BYTES) -> str:
    """The text of a regular UTF-8 file of at most ``max_bytes``."""
    data = read_user_bytes(path, what, max_bytes)
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as e:
        line = data[:e.start].count(b"\n") + 1
        raise UserInputError(f"{what} file {path} is not UTF-8 text (byte {data[e.start]:#04x} at offset "
                             f"{e.start}, line {line}): save it as UTF-8") from None


def nesting_depth(obj, limit: int = MAX_NESTING) -> int:
    """How deep lists and dicts nest in ``obj`` (stops counting past ``limit`` + 1; no recursion)."""
    deepest, stack = 0, [(obj, 0)]
    while stack:
        o, d = stack.pop()
        if isinstance(o, (list, tuple, dict)):
            d += 1
            deepest = max(deepest, d)
            if d > limit:
                return d
            stack.extend((v, d) for v in (o.values() if isinstance(o, dict) else o))
    return deepest


def parse_toml_text(text: str, source: str) -> dict:
    """TOML text as a dict; bad TOML or too deep nesting is a UserInputError naming ``source``."""
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise UserInputError(f"{source}: not valid TOML: {e}") from None
    except RecursionError:
        raise UserInputError(f"{source}: arrays or tables nested too deeply: at most {MAX_NESTING} levels "
                             "are allowed") from None
    if nesting_depth(data) > MAX_NESTING:
        raise UserInputError(f"{source}: arrays or tables nested too deeply: at most {MAX_NESTING} levels "
                             "are allowed")
    return data


def read_user_toml(path, what: str = "scenario") -> dict:
    """A regular UTF-8 TOML file of sane size and depth, as a dict."""
    return parse_toml_text(read_user_text(path, what), str(path))


def _toml_key(k: str) -> str:
    import re

    return k if re.fullmatch(r"[A-Za-z0-9_-]+", k) else json.dumps(k)


def _toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return repr(v)
    if isinstance(v, str):
        return json.dumps(v, ensure_ascii=False)
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{ " + ", ".join(f"{_toml_key(str(k))} = {_toml_value(x)}" for k, x in v.items()) + " }"
    raise TypeError(f"dump_toml: a {type(v).__name__} has no TOML form")


def dump_toml(data: dict) -> str:
    """``data`` (what ``tomllib`` reads: tables, arrays, strings, numbers, booleans) as TOML text
    that reads back to the same dict: scalars and arrays first, then each table, then each array
    of tables (how a scenario file is written; a campaign report writes its worst runs so)."""
    def table(d: dict, path: tuple[str, ...], out: list[str]) -> None:
        plain = {k: v for k, v in d.items() if not isinstance(v, dict)
                 and not (isinstance(v, list) and v and all(isinstance(x, dict) for x in v))}
        for k, v in plain.items():
            out.append(f"{_toml_key(str(k))} = {_toml_value(v)}")
        for k, v in d.items():
            if isinstance(v, dict):
                name = ".".join(_toml_key(str(p)) for p in path + (k,))
                out.append("")
                out.append(f"[{name}]")
                table(v, path + (k,), out)
        for k, v in d.items():
            if isinstance(v, list) and v and all(isinstance(x, dict) for x in v):
                name = ".".join(_toml_key(str(p)) for p in path + (k,))
                for item in v:
                    out.append("")
                    out.append(f"[[{name}]]")
                    table(item, path + (k,), out)

    lines: list[str] = []
    table(data, (), lines)
    return "\n".join(lines).lstrip("\n") + "\n"
