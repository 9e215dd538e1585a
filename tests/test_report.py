"""The campaign report (mmftc.campaign.report): its figures, the heatmap's numbers against the rows,
summary.html, campaign-report's rebuild, the worst runs' commands, and the campaigns it must
survive (one controller, no faulty run, no mpc)."""

import json
import shutil
import tomllib
from html.parser import HTMLParser
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest

from mmftc.campaign.report import REPORT_FIGURES, fault_name, magnitude_label
from mmftc.cli import main
from mmftc.userfiles import dump_toml

ROOT = Path(__file__).resolve().parents[1]
NEW_FIGURES = ("fault_cost_pairs.png", "fault_cost_ratio_cdf.png", "fault_cost_heatmap.png", "safety.png")


class _Page(HTMLParser):
    def __init__(self):
        super().__init__()
        self.images, self.remote, self.tags = [], [], []

    def handle_starttag(self, tag, attrs):
        self.tags.append(tag)
        for k, v in attrs:
            if k in ("src", "href") and v and ("://" in v or v.startswith("//")):
                self.remote.append(v)
            if tag == "img" and k == "src" and v.startswith("data:image/png;base64,"):
                self.images.append(v)


@pytest.fixture(scope="module")
def smoke(tmp_path_factory):
    out = tmp_path_factory.mktemp("report") / "smoke"
    assert main(["campaign", str(ROOT / "campaigns" / "smoke.toml"), "--out", str(out), "-q"]) == 0
    return out


def test_the_campaign_writes_a_self_contained_page_and_the_paired_figures(smoke):
    for f in NEW_FIGURES + ("stable_vs_magnitude.png",):
        assert (smoke / "figures" / f).stat().st_size > 1000, f
    page = _Page()
    text = (smoke / "summary.html").read_text()
    page.feed(text)
    page.close()
    assert len(page.images) >= 5 and not page.remote
    assert "script" not in page.tags and "link" not in page.tags
    assert "Not drawn" not in text                   # every figure could be drawn for smoke
    assert "[summary.html](summary.html)" in (smoke / "summary.md").read_text()


def test_campaign_report_rebuilds_it_byte_for_byte(smoke, tmp_path):
    again = tmp_path / "again"
    shutil.copytree(smoke, again)
    for f in list((again / "figures").iterdir()) + [again / "summary.html", again / "summary.md"]:
        f.unlink()
    shutil.rmtree(again / "worst")
    assert main(["campaign-report", str(again)]) == 0
    for f in [Path("summary.html"), Path("summary.md"), Path("summary.json")] + [
            Path("figures") / n for n in REPORT_FIGURES + ("fault_cost_heatmap.json",)]:
        assert (again / f).read_bytes() == (smoke / f).read_bytes(), f
    assert sorted(p.name for p in (again / "worst").iterdir()) == sorted(p.name for p in (smoke / "worst").iterdir())


def test_the_heatmaps_numbers_are_the_rows_medians(smoke):
    heat = json.loads((smoke / "figures" / "fault_cost_heatmap.json").read_text())
    rows = pq.read_table(smoke / "results.parquet").to_pylist()
    mpc = {(r["scenario_key"], r["fault_kind"], str(r["fault_actuators"]), r["fault_magnitude"], r["fault_onset"],
            r["mode"]): r["fault_cost_rms"] for r in rows if r["controller"] == "mpc" and r["fault_kind"] != "none"}
    assert set(heat) == {"mmftcs", "passive"}
    for c, d in heat.items():
        cells: dict = {}
        for r in rows:
            if r["controller"] != c or r["fault_kind"] == "none":
                continue
            ref = mpc[(r["scenario_key"], r["fault_kind"], str(r["fault_actuators"]), r["fault_magnitude"],
                       r["fault_onset"], r["mode"])]
            if ref > 1e-3:
                cells.setdefault((fault_name(r), r["fault_kind"], magnitude_label(r)[2]), []).append(
                    r["fault_cost_rms"] / ref)
        seen = 0
        for i, name in enumerate(d["rows"]):
            for j, (kind, label) in enumerate(d["columns"]):
                v = cells.get((name, kind, label))
                assert d["runs"][i][j] == (0 if v is None else len(v))
                if v is not None:
                    assert d["median_ratio"][i][j] == pytest.approx(float(np.median(v)), rel=1e-12)
                    seen += 1
        assert seen == len(cells) > 0


def test_a_worst_runs_command_reproduces_it(smoke, tmp_path, monkeypatch):
    text = (smoke / "summary.html").read_text()
    rows = {r["run_id"]: r for r in pq.read_table(smoke / "results.parquet").to_pylist()}
    start = text.index("<code>mmftc run worst/")
    cmd = text[start + len("<code>"):text.index("</code>", start)].split()
    rid = Path(cmd[2]).stem
    monkeypatch.chdir(smoke)
    cmd[cmd.index("--out") + 1] = str(tmp_path / "rerun")
    assert main(cmd[1:] + ["-q", "--no-figure"]) == 0
    m = json.loads((tmp_path / "rerun" / "metrics.json").read_text())["metrics"]
    assert m["yaw_rate_error_rms"] == pytest.approx(rows[rid]["yaw_rate_error_rms"], rel=1e-9)
    assert rows[rid]["controller"] == cmd[cmd.index("--controller") + 1]


TINY = """
name = "{name}"
controllers = {controllers}
fault_free_twins = {twins}

[[families]]
name = "f"
scenarios = ["step-steer-20"]
duration = 1.0
{faults}
"""
MODE = '[[families.faults]]\nkind = "mode"\nmode = [2]\nonset = [0.5]\n'


@pytest.mark.parametrize("name,controllers,faults,twins", [
    ("one", '["mmftcs"]', MODE, "true"),
    ("nofault", '["mmftcs", "mpc"]', '[[families.faults]]\nkind = "none"\n', "true"),
    ("nompc", '["mmftcs", "passive"]', MODE, "true"),
    ("notwins", '["mmftcs", "mpc"]', MODE, "false"),
])
def test_a_campaign_without_pairs_still_gets_a_report_that_says_why(tmp_path, name, controllers, faults, twins):
    spec = tmp_path / f"{name}.toml"
    spec.write_text(TINY.format(name=name, controllers=controllers, faults=faults, twins=twins))
    out = tmp_path / "o"
    assert main(["campaign", str(spec), "--out", str(out), "-q"]) == 0
    text = (out / "summary.html").read_text()
    assert "Not drawn:" in text and "Traceback" not in text
    assert not (out / "figures" / "fault_cost_pairs.png").exists()
    assert (out / "figures" / "safety.png").exists()


def test_campaign_report_on_a_folder_that_is_no_campaign_is_exit_2(tmp_path, capsys):
    for target in (tmp_path / "missing", tmp_path):
        assert main(["campaign-report", str(target)]) == 2
        err = capsys.readouterr().err.strip()
        assert len(err.splitlines()) == 1 and "campaign-report" in err


def test_dump_toml_reads_back_as_the_same_dict():
    from mmftc.sim.scenario import read_toml, shipped_dir, shipped_scenarios
    for n in shipped_scenarios():
        d = read_toml(shipped_dir() / f"{n}.toml")
        assert tomllib.loads(dump_toml(d)) == d, n
    d = {"a": 1, "b": {"c": [1, 2.5], "d": {"e": "x \"y\""}}, "f": [{"g": True, "h": {"i": -2}}, {"g": False}],
         "j k": [], "m": [[1, 2], ["a"]]}
    assert tomllib.loads(dump_toml(d)) == d
