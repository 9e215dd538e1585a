"""Operating status recognition (Section 3.1): the fuzzy engine, the recognizers behind one
protocol (``recognizer.py``), and the runtime reader of the shipped mode set (``modeset.py``)."""

from mmftc.recognizer.recognizer import FuzzyRecognizer, Recognition, Recognizer, Residual
from mmftc.recognizer.residual import ResidualConfig, ResidualRecognizer

__all__ = ["FuzzyRecognizer", "Recognition", "Recognizer", "Residual", "ResidualConfig", "ResidualRecognizer",
           "make_recognizer"]


def make_recognizer(kind: str, **settings) -> Recognizer:
    """A recognizer by name: ``"fuzzy"`` (the paper's) or ``"residual"`` (``residual.py``, its
    ``ResidualConfig`` fields as ``settings``)."""
    if kind == "fuzzy" and not settings:
        return FuzzyRecognizer()
    if kind == "residual":
        return ResidualRecognizer(ResidualConfig(**settings))
    raise ValueError(f"recognizer = {kind!r} is not allowed: must be 'fuzzy' or 'residual'")
