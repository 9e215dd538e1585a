"""The typical operating mode set as the recognizer reads it at run time.

A mode set file (made offline by :mod:`mmftc.calibration`, Section 3.1.1) holds the
measured feature intervals per mode (our Table 3), the levels' membership functions
(Fig. 5, derived) and the 30 rules, for one of two feature sets:

* ``residual`` (``data/modeset.json``, the recognizer of ``mmftcs-fuzzy``): the three
  fault-type coordinates of the actuator residuals (``recognizer/features.py``);
* ``tracking`` (``data/modeset-tracking.json``, ``mmftcs-fuzzy-tracking``): the paper's
  tracking errors [dbeta, dalpha_f, kappa_fl], computed here from a state and its reference.

This module reads such a file and builds the Mamdani system of the recognizer.  It imports
nothing of the calibration, which simulates the closed loop.
"""

from __future__ import annotations

import json
from importlib import resources
from pathlib import Path

import numpy as np

from mmftc.errors import UserInputError
from mmftc.faults import MODES
from mmftc.recognizer import features as residual_features
from mmftc.recognizer.fuzzy import FIS, MF, Rule, Variable

LEVEL_NAMES = (("S", "M", "B"), ("VS", "S", "M", "B", "VB"), ("M", "B"))
"""The paper's levels of its three inputs (Fig. 5): three, five and two."""
FEATURE_SETS = {"residual": residual_features.FEATURES, "tracking": ("dbeta", "dalpha_f", "kappa_fl")}
"""The features of each feature set, in the order of the fuzzy system's inputs."""
MODESET_FILES = {"residual": "modeset.json", "tracking": "modeset-tracking.json"}
"""The shipped mode set of each feature set, in ``mmftc/data``."""
FEATURE_CONTROLLERS = {"residual": "oracle", "tracking": "mpc"}
"""The controller each feature set is measured with by default (the calibration, the recognition
study); the residual features only with ``oracle`` (:func:`feature_controller`)."""


def feature_controller(feature_set: str, controller: str | None = None, what: str = "controller") -> str:
    """The controller the features of ``feature_set`` are measured with: ``controller``, or (None) the
    feature set's default, ``FEATURE_CONTROLLERS``.  The one home of the rule that the residual
    features are measured with the oracle: its observer reads the actuator residuals
    (``RecognisingOracle``); another controller for them is a ``UserInputError`` (a ``ValueError``)
    that names ``what`` (the option or field that gave it)."""
    if controller is None:
        return FEATURE_CONTROLLERS[feature_set]
    need = FEATURE_CONTROLLERS["residual"]
    if feature_set == "residual" and controller != need:
        raise UserInputError(f"{what} = {controller!r} is not allowed with the residual features: they are "
                             f"measured with {need!r} (its observer reads the actuator residuals)")
    return controller
FEATURES = FEATURE_SETS["tracking"]
"""The paper's tracking-error features (``features_from``)."""


def levels(feature_set: str) -> dict[str, tuple[str, ...]]:
    """The level names of each feature of a feature set (3, 5 and 2 levels, as the paper's)."""
    return dict(zip(FEATURE_SETS[feature_set], LEVEL_NAMES))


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
    return FIS(f"mmftc_recognizer_{feature_set_of(ms)}", inputs, outputs, rules, num_points=OUTPUT_POINTS)


def modeset_json(ms: dict) -> str:
    return json.dumps(ms, indent=1, sort_keys=False) + "\n"


def check_modeset_file(path) -> None:
    """A user's mode set file is a regular UTF-8 JSON file of sane size (``mmftc.userfiles``); a
    ``UserInputError`` says what it is not."""
    from mmftc.userfiles import read_user_text
    text = read_user_text(path, "mode set")
    try:
        json.loads(text)
    except RecursionError:
        raise UserInputError(f"mode set file {path}: nested too deeply") from None
    except ValueError as e:
        raise UserInputError(f"mode set file {path}: not valid JSON ({e})") from None


def feature_set_of(ms: dict) -> str:
    """The feature set a mode set is made for (files without the key are tracking ones)."""
    return ms.get("feature_set", "tracking")


def load_modeset(path=None, feature_set: str = "residual") -> dict:
    """A mode set file (default: the shipped one of ``feature_set``)."""
    if path is None:
        if feature_set not in MODESET_FILES:
            raise ValueError(f"feature_set = {feature_set!r} is not allowed: must be one of {', '.join(MODESET_FILES)}")
        return json.loads((resources.files("mmftc") / "data" / MODESET_FILES[feature_set]).read_text())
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
