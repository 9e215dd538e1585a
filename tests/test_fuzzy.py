"""The Mamdani engine: against scikit-fuzzy, .fis files, centroids with known answers, edge cases."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from mmftc.recognizer.modeset import load_modeset, modeset_fis
from mmftc.recognizer.fuzzy import FIS, MF, Rule, Variable

skfuzzy = pytest.importorskip("skfuzzy")
from mmftc.recognizer.compare import skfuzzy_eval, to_skfuzzy  # noqa: E402


@pytest.fixture(scope="module", params=["residual", "tracking"])
def fis(request):
    """The shipped recognizers' systems: on the residual features and on the tracking errors."""
    return modeset_fis(load_modeset(feature_set=request.param))


def test_membership_functions_match_scikit_fuzzy():
    x = np.linspace(-1, 3, 801)
    np.testing.assert_allclose(MF("trimf", (0, 1, 2))(x), skfuzzy.trimf(x, [0, 1, 2]), atol=1e-15)
    np.testing.assert_allclose(MF("trapmf", (0, 0.5, 1.5, 2))(x), skfuzzy.trapmf(x, [0, 0.5, 1.5, 2]), atol=1e-15)
    np.testing.assert_allclose(MF("gaussmf", (0.3, 1.0))(x), skfuzzy.gaussmf(x, 1.0, 0.3), atol=1e-15)
    # shoulders (a == b, c == d) are 1 at the edge
    assert MF("trapmf", (0, 0, 1, 2))(0.0) == 1.0 and MF("trapmf", (0, 1, 2, 2))(2.0) == 1.0


def test_recognizer_agrees_with_scikit_fuzzy_to_1e6(fis):
    """Each shipped recognizer (3 inputs, 30 rules, 8 outputs) on 100 random inputs."""
    sim, ins, outs = to_skfuzzy(fis)
    rng = np.random.default_rng(0)
    X = np.column_stack([rng.uniform(*v.range, 100) for v in fis.inputs])
    ours = fis.evaluate(X).outputs
    theirs = np.array([skfuzzy_eval(sim, ins, outs, x) for x in X])
    np.testing.assert_allclose(ours, theirs, atol=1e-6, rtol=0)
    assert np.abs(ours - theirs).max() < 1e-9      # in fact to round-off


def _random_system(rng, n_in=2, n_out=2):
    def partition(n, lo, hi, kind):
        c = np.linspace(lo, hi, n)
        h = c[1] - c[0]
        if kind == "trimf":
            return tuple((f"T{i}", MF("trimf", (ci - h, ci, ci + h))) for i, ci in enumerate(c))
        return tuple((f"T{i}", MF("trapmf", (ci - h, ci - 0.2 * h, ci + 0.2 * h, ci + h))) for i, ci in enumerate(c))
    ins = tuple(Variable(f"x{j}", (0.0, float(rng.uniform(1, 5))),
                         partition(int(rng.integers(2, 5)), 0.0, 1.0, "trapmf"))
                for j in range(n_in))
    ins = tuple(Variable(v.name, v.range, partition(len(v.terms), *v.range, "trapmf")) for v in ins)
    outs = tuple(Variable(f"y{o}", (-1.0, 1.0), partition(int(rng.integers(3, 7)), -1.0, 1.0, "trimf"))
                 for o in range(n_out))
    rules = []
    for _ in range(int(rng.integers(3, 9))):
        ante = tuple(int(rng.integers(0, len(v.terms) + 1)) for v in ins)
        if all(a == 0 for a in ante):
            ante = (1,) + ante[1:]
        cons = tuple(int(rng.integers(1, len(v.terms) + 1)) for v in outs)
        rules.append(Rule(ante, cons, 1.0, int(rng.integers(1, 3))))
    return FIS("random", ins, outs, tuple(rules), num_points=401)


@pytest.mark.parametrize("seed", range(6))
def test_random_systems_agree_with_scikit_fuzzy(seed):
    rng = np.random.default_rng(seed)
    f = _random_system(rng)
    sim, ins, outs = to_skfuzzy(f)
    X = np.column_stack([rng.uniform(*v.range, 40) for v in f.inputs])
    res = f.evaluate(X)
    for x, y, ok in zip(X, res.outputs, res.fired):
        if not ok.all():
            continue   # scikit-fuzzy raises where no rule fires; tested separately
        np.testing.assert_allclose(y, skfuzzy_eval(sim, ins, outs, x), atol=1e-9)


def test_fis_file_round_trip(fis, tmp_path):
    p = tmp_path / "r.fis"
    fis.save(p)
    back = FIS.load(p, num_points=fis.num_points)
    X = np.random.default_rng(1).uniform(0, 0.02, (100, 3))
    np.testing.assert_array_equal(back.evaluate(X).outputs, fis.evaluate(X).outputs)
    assert back.to_fis() == fis.to_fis()


MATLAB_TEXT = """[System]
Name='tipper'
Type='mamdani'
Version=2.0
NumInputs=2
NumOutputs=1
NumRules=3
AndMethod='min'
OrMethod='max'
ImpMethod='min'
AggMethod='max'
DefuzzMethod='centroid'

[Input1]
Name='service'
Range=[0 10]
NumMFs=3
MF1='poor':'gaussmf',[1.5 0]
MF2='good':'gaussmf',[1.5 5]
MF3='excellent':'gaussmf',[1.5 10]

[Input2]
Name='food'
Range=[0 10]
NumMFs=2
MF1='rancid':'trapmf',[0 0 1 3]
MF2='delicious':'trapmf',[7 9 10 10]

[Output1]
Name='tip'
Range=[0 30]
NumMFs=3
MF1='cheap':'trimf',[0 5 10]
MF2='average':'trimf',[10 15 20]
MF3='generous':'trimf',[20 25 30]

[Rules]
1 1, 1 (1) : 2
2 0, 2 (1) : 1
3 2, 3 (1) : 2
"""


def test_reads_a_matlab_fis_file():
    f = FIS.from_fis(MATLAB_TEXT, num_points=101, centroid="discrete")
    assert [v.name for v in f.inputs] == ["service", "food"] and len(f.rules) == 3
    assert f.rules[0].connection == 2 and f.rules[1].antecedent == (2, 0)
    # service = 5 (good, exactly 1), food = 5 (neither): only rule 2 fires fully -> 'average'
    y = f.evaluate([5.0, 5.0]).outputs[0]
    assert y == pytest.approx(15.0, abs=1e-9)      # symmetric triangle: its centre


def test_centroid_of_a_clipped_triangle_is_exact():
    out = Variable("y", (0.0, 4.0), (("A", MF("trimf", (0.0, 1.0, 4.0))),))
    inp = Variable("x", (0.0, 1.0), (("L", MF("trapmf", (0.0, 0.0, 0.0, 1.0))),))
    f = FIS("t", (inp,), (out,), (Rule((1,), (1,)),), num_points=1001)
    h = 0.4   # firing at x = 0.6
    y = f.evaluate([0.6]).outputs[0]
    # trapezoid under min(0.4, tri): vertices (0,0) (0.4,0.4) (2.8,0.4) (4,0); exact centroid by formula
    xs = np.array([0.0, 0.4, 2.8, 4.0])
    ys = np.array([0.0, h, h, 0.0])
    area = np.sum(0.5 * (ys[1:] + ys[:-1]) * np.diff(xs))
    mom = np.sum(np.diff(xs) * (xs[:-1] * (2 * ys[:-1] + ys[1:]) + xs[1:] * (ys[:-1] + 2 * ys[1:])) / 6)
    assert y == pytest.approx(mom / area, abs=1e-12)
    # MATLAB's discrete sum on 101 points is within the grid's resolution of it
    fd = FIS("t", (inp,), (out,), (Rule((1,), (1,)),), num_points=101, centroid="discrete")
    assert abs(fd.evaluate([0.6]).outputs[0] - mom / area) < 0.01


def test_no_rule_fires_gives_the_midpoint_and_says_so():
    inp = Variable("x", (0.0, 10.0), (("low", MF("trimf", (0.0, 1.0, 2.0))),))
    out = Variable("y", (2.0, 8.0), (("a", MF("trimf", (2.0, 3.0, 4.0))),))
    f = FIS("t", (inp,), (out,), (Rule((1,), (1,)),))
    res = f.evaluate(np.array([[5.0], [1.0]]))
    assert res.outputs[0, 0] == 5.0 and not res.fired[0, 0]
    assert res.fired[1, 0] and np.isfinite(res.outputs[1, 0])


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_non_finite_inputs_are_rejected(fis, bad):
    with pytest.raises(ValueError, match=f"{fis.inputs[1].name}.*not finite"):
        fis.evaluate([0.001, bad, 0.001])


def test_fis_validation():
    v = Variable("x", (0.0, 1.0), (("a", MF("trimf", (0, 0.5, 1))),))
    with pytest.raises(ValueError, match="rule 1 names term 2"):
        FIS("t", (v,), (v,), (Rule((2,), (1,)),))
    with pytest.raises(ValueError, match="MF.kind"):
        MF("bellmf", (1, 2, 3))
    with pytest.raises(ValueError, match="non-decreasing"):
        MF("trimf", (1, 0, 2))
    with pytest.raises(ValueError, match="only 'mamdani'"):
        FIS.from_fis(MATLAB_TEXT.replace("Type='mamdani'", "Type='sugeno'"))


@settings(max_examples=200, deadline=None)
@given(st.lists(st.floats(-1e6, 1e6), min_size=3, max_size=3))
def test_outputs_are_finite_and_in_range_for_any_finite_input(fis, x):
    res = fis.evaluate(x)
    assert np.all(np.isfinite(res.outputs)) and np.all((res.outputs >= 0) & (res.outputs <= 1))


@pytest.mark.parametrize("seed", range(8))
@pytest.mark.parametrize("centroid", ["polyline", "discrete"])
def test_compiled_evaluation_equals_the_numpy_reference(seed, centroid):
    """fastfis.evaluate (the default) against FIS.evaluate's numpy code, on random systems with
    gaussian, triangular and trapezoidal terms, negated antecedents, OR rules, rule weights,
    inputs inside and outside the ranges, and rows where no rule fires."""
    from dataclasses import replace
    rng = np.random.default_rng(100 + seed)
    f = _random_system(rng, n_in=3, n_out=3)
    ins = list(f.inputs)
    lo, hi = ins[0].range
    ins[0] = Variable(ins[0].name, ins[0].range,
                      ins[0].terms + (("G", MF("gaussmf", (0.3 * (hi - lo), lo + 0.4 * (hi - lo)))),))
    rules = [Rule(tuple(-a if (a and rng.random() < 0.3) else a for a in r.antecedent), r.consequent,
                  float(rng.uniform(0.2, 1.0)), r.connection) for r in f.rules]
    rules.append(Rule((len(ins[0].terms),) + (0,) * (len(ins) - 1), (1,) * len(f.outputs), 1.0, 1))
    f = replace(f, inputs=tuple(ins), rules=tuple(rules), centroid=centroid)
    ref = replace(f, compiled=False)
    X = np.column_stack([rng.uniform(v.range[0] - 1, v.range[1] + 1, 120) for v in f.inputs])
    a, b = f.evaluate(X), ref.evaluate(X)
    np.testing.assert_allclose(a.outputs, b.outputs, atol=1e-12)
    np.testing.assert_array_equal(a.fired, b.fired)
    np.testing.assert_allclose(a.firing, b.firing, atol=0)
    one = f.evaluate(X[0])
    np.testing.assert_allclose(one.outputs, b.outputs[0], atol=1e-12)


def test_shipped_recognizer_compiled_equals_reference(fis):
    from dataclasses import replace
    rng = np.random.default_rng(5)
    X = np.column_stack([rng.uniform(v.range[0] * 1.5, v.range[1] * 1.5, 300) for v in fis.inputs])
    np.testing.assert_allclose(fis.evaluate(X).outputs, replace(fis, compiled=False).evaluate(X).outputs,
                               atol=1e-12)
