"""Fuzz (issue 17): scenario and campaign files with non-finite numbers, wrong types, deep nesting,
random bytes and huge values.  Each one either exits 2 with one line (no traceback) or runs and
finishes."""

import json

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from mmftc.cli import main
from mmftc.userfiles import dump_toml


_toml = dump_toml
"""The files are written by the library's TOML writer (``userfiles.dump_toml``, which reads back as
the same dict: tests/test_report.py)."""


def _deep(n: int):
    v = 1
    for _ in range(n):
        v = [v]
    return v


BAD = st.one_of(
    st.sampled_from([float("nan"), float("inf"), -float("inf"), True, False, 0, -1, 0.0, -0.0, 1e308, -1e308,
                     2**62, -(2**62), 5e-324, "", "x", "1.5", [], {}, [1.0, 2.0], {"a": 1}]),
    st.floats(allow_nan=True, allow_infinity=True),
    st.integers(min_value=-(2**63), max_value=2**63 - 1),
    st.text(max_size=6),
    st.integers(min_value=30, max_value=300).map(_deep),
)

# a small valid scenario (a few steps) and where a value can be put in it
SCENARIO = {"name": "f", "Ts": 0.05, "steps": 4,
            "speed": {"initial": 20.0}, "road": {"mu": 1.0},
            "steer": {"kind": "step", "angle_deg": 1.0, "start": 0.05},
            "sensors": {"seed": 1, "gamma": 0.001},
            "faults": [{"actuators": "T_fl", "kind": "loss_of_effectiveness", "sigma": 0.5, "start": 0.05}]}
PLACES = [("name",), ("Ts",), ("steps",), ("duration",), ("description",), ("speed", "initial"),
          ("speed", "target"), ("road", "mu"), ("road", "mu_table"), ("road", "mu_right"), ("road", "split_start"),
          ("steer", "kind"), ("steer", "angle_deg"), ("steer", "start"), ("steer", "rise_time"),
          ("steer", "table"), ("steer", "frequency"), ("sensors", "seed"), ("sensors", "gamma"),
          ("sensors", "kappa"), ("vehicle", "body"), ("vehicle", "limits"), ("faults", 0, "sigma"),
          ("faults", 0, "start"), ("faults", 0, "end"), ("faults", 0, "actuators"), ("extra",)]


def _put(doc, where, value):
    d = json.loads(json.dumps(SCENARIO))
    if where == ("duration",):
        d.pop("steps")
    if where[0] == "vehicle":
        d["vehicle"] = {where[1]: {"m": value} if where[1] == "body" else {"torque_max": value}}
        return d
    node = d
    for k in where[:-1]:
        node = node.setdefault(k, {}) if isinstance(k, str) else node[k]
    node[where[-1]] = value
    return d


def _check(code: int, err: str) -> None:
    assert "Traceback" not in err, err
    if code == 2:
        lines = err.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith("mmftc: error: "), err
    else:
        assert code in (0, 1), (code, err)     # ran and finished (1: a verdict, not a crash)


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture,
                                                                 HealthCheck.too_slow])
@given(where=st.sampled_from(PLACES), value=BAD, raw=st.one_of(st.none(), st.binary(max_size=200)))
def test_fuzzed_scenario_files(tmp_path_factory, capsys, where, value, raw):
    folder = tmp_path_factory.mktemp("fz")
    p = folder / "s.toml"
    if raw is not None and len(raw) % 3 == 0:       # a third of the cases: random bytes
        p.write_bytes(raw)
    else:
        p.write_text(_toml(_put(SCENARIO, where, value)))
    code = main(["run", str(p), "--controller", "passive", "--out", str(folder / "o"), "-q", "--no-figure"])
    _check(code, capsys.readouterr().err)


CAMPAIGN = {"name": "fz", "controllers": ["passive"],
            "families": [{"name": "f", "scenarios": ["step-steer-20"], "duration": 0.2, "speed": [20.0],
                          "mu": [1.0], "seed": [0],
                          "faults": [{"kind": "offset", "actuators": ["T_fl"], "magnitude": [5.0],
                                      "onset": [0.05]}]}]}
CPLACES = [("name",), ("controllers",), ("families", 0, "duration"), ("families", 0, "speed"),
           ("families", 0, "mu"), ("families", 0, "seed"), ("families", 0, "scenarios"),
           ("families", 0, "faults", 0, "magnitude"), ("families", 0, "faults", 0, "onset"),
           ("families", 0, "faults", 0, "end"), ("families", 0, "faults", 0, "kind")]


def _cput(where, value, in_list: bool):
    d = json.loads(json.dumps(CAMPAIGN))
    node = d
    for k in where[:-1]:
        node = node[k]
    node[where[-1]] = [value] if in_list and isinstance(node.get(where[-1]), list) else value
    return d


def _campaign_toml(d: dict) -> str:
    return dump_toml(d)


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture,
                                                                 HealthCheck.too_slow])
@given(where=st.sampled_from(CPLACES), value=BAD, in_list=st.booleans(),
       raw=st.one_of(st.none(), st.binary(max_size=200)))
def test_fuzzed_campaign_files(tmp_path_factory, capsys, where, value, in_list, raw):
    folder = tmp_path_factory.mktemp("fzc")
    p = folder / "c.toml"
    if raw is not None and len(raw) % 4 == 0:
        p.write_bytes(raw)
    else:
        p.write_text(_campaign_toml(_cput(where, value, in_list)))
    code = main(["campaign", str(p), "--out", str(folder / "o"), "-q", "--workers", "1", "--no-figures"])
    _check(code, capsys.readouterr().err)


@pytest.mark.parametrize("n", [40, 600])
def test_deep_nesting_anywhere(tmp_path, capsys, n):
    p = tmp_path / "s.toml"
    p.write_text(_toml(_put(SCENARIO, ("steer", "table"), "DEEP")).replace('"DEEP"', "[" * n + "1" + "]" * n))
    _check(main(["run", str(p), "--out", str(tmp_path / "o"), "-q", "--no-figure"]), capsys.readouterr().err)
