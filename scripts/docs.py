#!/usr/bin/env python3
"""The HTML documentation: python3 scripts/docs.py [--out DIR] [--force]

Builds the guides (docs/*.md) and the API reference (one page per public module of mmftc,
rendered from its docstrings by mkdocstrings) into build/docs (or DIR); DIR/index.html is the
front page.  The configuration is mkdocs.yml at the repository root; its hook
scripts/_mkdocs_hooks.py generates the front page, the API pages and the nav at build time.
The build is `mkdocs build --strict`: a broken link or a docstring warning fails it.  Nothing is
downloaded while building.

Creates .venv on first use like scripts/test.py (the test extra includes the docs extra).  As
every mmftc command's output folder, DIR is replaced only whole: one that already holds files
is refused unless --force, and a failed build leaves it as it was.
"""

import importlib.util
import os
import subprocess
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _bootstrap import ROOT, run_in_venv  # noqa: E402

NEEDS = ("mkdocs", "mkdocstrings", "mkdocstrings_handlers.python")
USAGE = "usage: python3 scripts/docs.py [--out DIR] [--force]"


def parse(args: list[str]) -> tuple[str, bool]:
    out, force, rest = str(ROOT / "build" / "docs"), False, list(args)
    while rest:
        a = rest.pop(0)
        if a == "--out" and rest:
            out = rest.pop(0)
        elif a.startswith("--out="):
            out = a.split("=", 1)[1]
        elif a == "--force":
            force = True
        elif a in ("-h", "--help"):
            print(__doc__.strip())
            sys.exit(0)
        else:
            sys.exit(f"{USAGE}\ndocs: error: unknown argument {a!r}")
    return str(Path(out).absolute()), force


def build(out: str, force: bool) -> int:
    """Run inside the venv: mkdocs into a staged folder, moved into place when it succeeded."""
    try:
        missing = [m for m in NEEDS if importlib.util.find_spec(m) is None]
    except ImportError:
        missing = list(NEEDS)
    if missing:
        print("docs: error: mkdocs and mkdocstrings[python] are not installed: pip install -e .[docs]",
              file=sys.stderr)
        return 2
    from mmftc.atomic import StagedFolder
    from mmftc.errors import UserInputError
    try:
        staged = StagedFolder(out, force)
    except UserInputError as e:
        print(f"docs: error: {e}", file=sys.stderr)
        return 2
    rc = subprocess.call([sys.executable, "-m", "mkdocs", "build", "--strict", "--clean",
                          "--config-file", str(ROOT / "mkdocs.yml"), "--site-dir", str(staged.tmp)],
                         cwd=ROOT)
    if rc != 0:
        staged.abort()
        print(f"docs: error: mkdocs build failed (exit {rc}); {out} left as it was", file=sys.stderr)
        return 1
    try:
        staged.commit()
    except UserInputError as e:
        print(f"docs: error: {e}", file=sys.stderr)
        return 2
    print(f"docs: wrote {Path(out) / 'index.html'}")
    return 0


if __name__ == "__main__":
    out, force = parse(sys.argv[1:])
    if os.environ.get("MMFTC_IN_VENV") != "1":
        os.environ["MMFTC_IN_VENV"] = "1"
        sys.exit(run_in_venv([__file__, "--out", out] + (["--force"] if force else [])))
    sys.exit(build(out, force))
