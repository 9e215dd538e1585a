"""The typical operating mode set as the recognizer reads it at run time.

The mode set file (``data/modeset.json``, made offline by :mod:`mmftc.calibration`,
Section 3.1.1) holds the measured feature intervals per mode (our Table 3), the
levels' membership functions (Fig. 5, derived) and the 30 rules.  This module reads
such a file, computes the paper's three features from a state and its reference,
and builds the Mamdani system of the recognizer.  It imports nothing of the
calibration, which simulates the closed loop.
"""

from __future__ import annotations

import json
from importlib import resources
from pathlib import Path

import numpy as np

from mmftc.errors import UserInputError
from mmftc.faults import MODES
from mmftc.recognizer.fuzzy import FIS, MF, Rule, Variable

FEATURES = ("dbeta", "dalpha_f", "kappa_fl")
LEVELS = {"dbeta": ("S", "M", "B"), "dalpha_f": ("VS", "S", "M", "B", "VB"), "kappa_fl": ("M", "B")}
OUTPUT_LEVELS = ("VS", "MS", "S", "M", "B", "MB", "VB", "SB")
OUTPUT_POINTS = 141   # step 1/140: the output triangles' breakpoints (multiples of 1/7) fall on the grid
FORMAT_VERSION = 1


def sig6(v: float) -> float:
    """A number rounded to 6 significant digits (so a mode set file is the same on every machine)."""
    return float(f"{v:.6g}")


def features_from(x, ref):
    """[dbeta, dalpha_f, kappa_fl] from states x (..., 8) and references (..., 8)."""
    x = np.asarray(x, dtype=float)
    ref = np.asarray(ref, dtype=float)
    return np.stack([np.abs(x[..., 0] - ref[..., 0]), np.abs(x[..., 2] - ref[..., 2]), x[..., 4]], axis=-1)


def variable(name: str, spec: dict) -> Variable:
    """A fuzzy input variable from its mode set entry (range and trapmf terms)."""
    return Variable(name, tuple(spec["range"]),
                    tuple((t, MF(kind, tuple(p))) for t, (kind, p) in spec["terms"].items()))


def modeset_fis(ms: dict) -> FIS:
    """The recognizer's Mamdani system from a mode set."""
    inputs = tuple(variable(f, ms["membership"][f]) for f in ms["features"])
    n_out = len(ms["output_levels"])
    step = 1.0 / (n_out - 1)
    out_terms = tuple((name, MF("trimf", (sig6((i - 1) * step), sig6(i * step), sig6((i + 1) * step))))
                      for i, name in enumerate(ms["output_levels"]))
    outputs = tuple(Variable(f"theta{m}", (0.0, 1.0), out_terms) for m in MODES)
    rules = tuple(Rule((i, j, k), tuple(levels)) for i, j, k, levels in ms["rules"])
    return FIS("mmftc_recognizer", inputs, outputs, rules, num_points=OUTPUT_POINTS)


def modeset_json(ms: dict) -> str:
    return json.dumps(ms, indent=1, sort_keys=False) + "\n"


def load_modeset(path=None) -> dict:
    """A mode set file (default: the shipped one)."""
    if path is None:
        return json.loads((resources.files("mmftc") / "data" / "modeset.json").read_text())
    try:
        ms = json.loads(Path(path).read_text())
    except OSError as e:
        raise UserInputError(f"cannot read mode set {path}: {e.strerror}") from None
    except json.JSONDecodeError as e:
        raise UserInputError(f"{path}: not a mode set (invalid JSON: {e})") from None
    for key in ("features", "membership", "rules", "output_levels"):
        if key not in ms:
            raise UserInputError(f"{path}: not a mode set (no {key!r})")
    return ms
