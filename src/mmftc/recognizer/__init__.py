"""Operating status recognition (Section 3.1): the fuzzy engine, the recognizers behind one
protocol (``recognizer.py``), and the runtime reader of the shipped mode set (``modeset.py``)."""

from mmftc.recognizer.features import ResidualFeatureConfig, ResidualFeatures
from mmftc.recognizer.recognizer import FuzzyRecognizer, Recognition, Recognizer, Residual, ResidualFuzzyRecognizer
from mmftc.recognizer.estimator import EstimatorConfig, FaultEstimator
from mmftc.recognizer.residual import EstimatingConfig, EstimatingRecognizer, ResidualConfig, ResidualRecognizer

__all__ = ["FuzzyRecognizer", "ResidualFuzzyRecognizer", "ResidualFeatureConfig", "ResidualFeatures", "Recognition",
           "Recognizer", "Residual", "ResidualConfig", "ResidualRecognizer", "EstimatingConfig", "EstimatingRecognizer",
           "EstimatorConfig", "FaultEstimator", "make_recognizer"]


def make_recognizer(kind: str, actuated=None, **settings) -> Recognizer:
    """A recognizer by name: ``"estimating"`` or ``"residual"`` (``residual.py``, their config
    fields as ``settings``), ``"fuzzy"`` (the paper's Mamdani system on the residual features,
    ``ResidualFeatureConfig`` fields and ``weighting``, ``threshold``, ``power`` as ``settings``) or
    ``"fuzzy-tracking"`` (the same system on the paper's tracking errors).  ``actuated``: which of
    the six actuators the car has (the residual recognizers' groups; the fuzzy ones read group
    residuals or tracking errors, where an absent rear steer's residual is zero)."""
    if kind == "fuzzy-tracking" and not settings:
        return FuzzyRecognizer()
    if kind == "fuzzy":
        own = {k: settings.pop(k) for k in ("weighting", "threshold", "power", "magnitudes") if k in settings}
        return ResidualFuzzyRecognizer(config=ResidualFeatureConfig(**settings), **own)
    if kind == "residual":
        return ResidualRecognizer(ResidualConfig(**settings), actuated=actuated)
    if kind == "estimating":
        fields = ("fault_prior", "quality_power", "held_min", "variant_blend")
        mine = {k: settings.pop(k) for k in fields if k in settings}
        return EstimatingRecognizer(EstimatingConfig(estimator=EstimatorConfig(**settings), **mine),
                                    actuated=actuated)
    raise ValueError(f"recognizer = {kind!r} is not allowed: "
                     "must be 'estimating', 'residual', 'fuzzy' or 'fuzzy-tracking'")
