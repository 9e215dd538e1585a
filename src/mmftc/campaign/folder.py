"""A campaign's output folder, checked before any work: where it may be written, and whether it
holds this campaign (resumed), nothing (started), or anything else (refused, or with ``force``
replaced whole)."""

from __future__ import annotations

import json
import os
import shutil
import tempfile
from pathlib import Path

from mmftc.errors import UserInputError


def check_campaign_out(out) -> None:
    """A campaign's --out, checked before any work: not empty, not a file, writable."""
    if out is None or str(out).strip() == "":
        raise UserInputError("--out is empty: give the campaign's output folder")
    p = Path(out)
    if (p.exists() or p.is_symlink()) and not p.is_dir():
        raise UserInputError(f"--out {p} is a file, not a folder: give a folder")
    probe = p if p.is_dir() else p.absolute().parent
    while not probe.exists():
        probe = probe.parent
    if not probe.is_dir():
        raise UserInputError(f"--out {p}: cannot write there ({probe} is not a folder)")
    if not os.access(probe, os.W_OK | os.X_OK):
        raise UserInputError(f"--out {p}: cannot write there (permission denied in {probe})")
    try:
        tempfile.TemporaryDirectory(dir=probe).cleanup()
    except OSError as e:
        raise UserInputError(f"--out {p}: cannot write there ({e.strerror or type(e).__name__})") from None


def claim_campaign_folder(out, spec_hash: str, force: bool = False, dry_run: bool = False) -> str | None:
    """A campaign folder holds one campaign: the same spec (``spec_hash``) resumes; a folder that holds
    anything else (another campaign, other files) is refused, or with ``force`` removed whole (with
    ``dry_run`` only said).  Returns the line to tell the user, or None."""
    out = Path(out)
    if not out.is_dir() or next(iter(out.iterdir()), None) is None:
        return None
    same = False
    try:
        old = json.loads((out / "campaign.json").read_bytes())
        same = isinstance(old, dict) and old.get("spec_hash") == spec_hash
    except (OSError, ValueError):
        pass
    if same and not force:
        return None
    if not force:
        what = "a different campaign" if (out / "campaign.json").exists() else "other files"
        raise UserInputError(f"--out {out} holds {what}: give --force to replace that folder whole, or choose "
                             "another folder")
    if dry_run:
        return f"  --force: {out} would be replaced whole"
    shutil.rmtree(out)
    return f"  --force: replaced {out} whole; the campaign starts afresh"


__all__ = ["check_campaign_out", "claim_campaign_folder"]
