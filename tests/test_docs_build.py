"""The HTML documentation (scripts/docs.py, mkdocs.yml): it builds in strict mode, has a front
page, one API page per public module with the docstrings in it, and the guides."""

import html
import importlib.util
import inspect
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
SCRIPT = ROOT / "scripts" / "docs.py"


def _run(*args):
    # this interpreter is the project's venv: no bootstrap step inside a test
    env = dict(os.environ, MMFTC_IN_VENV="1")
    return subprocess.run([sys.executable, str(SCRIPT), *map(str, args)], cwd=ROOT, env=env,
                          capture_output=True, text=True, timeout=600)


def _text(page: Path) -> str:
    """A page's visible text: tags dropped, entities decoded, white space collapsed."""
    s = page.read_text(encoding="utf-8")
    s = re.sub(r"<(script|style)\b.*?</\1>", " ", s, flags=re.S)
    return re.sub(r"\s+", " ", html.unescape(re.sub(r"<[^>]+>", "", s)))


def _first_sentence(obj) -> str:
    doc = inspect.getdoc(obj).split("\n\n")[0].replace("\n", " ")
    return re.sub(r"\s+", " ", doc.split(". ")[0].replace("``", "").replace("`", "")).strip()


def _modules():
    spec = importlib.util.spec_from_file_location("_mkdocs_hooks", ROOT / "scripts" / "_mkdocs_hooks.py")
    hooks = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(hooks)
    return hooks.public_modules()


@pytest.fixture(scope="module")
def site(tmp_path_factory):
    out = tmp_path_factory.mktemp("docs") / "site"
    modules = _modules()                  # the modules as the build finds them
    r = _run("--out", out)
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-3000:]
    return out, modules


def test_front_page_and_guides(site):
    site, _ = site
    assert (site / "index.html").is_file()
    index = (site / "index.html").read_text(encoding="utf-8")
    assert 'href="api/index.html"' in index
    for guide in (ROOT / "docs").glob("*.md"):
        assert (site / guide.with_suffix(".html").name).is_file(), guide.name
        assert f'href="{guide.stem}.html"' in index, guide.name
    # the figures a guide shows are there; the rest of docs/results/ (command outputs) is not
    assert (site / "results" / "paper" / "figures" / "test1_mmftcs.png").is_file()
    assert not [p for p in (site / "results").rglob("*") if p.suffix in (".json", ".md", ".html", ".csv")]


def test_api_pages_carry_the_docstrings(site):
    import mmftc
    from mmftc.control import lqr_mpc

    site, modules = site
    assert {"mmftc", "mmftc.sim.loop", "mmftc.control.lqr_mpc"} <= set(modules)
    for m in modules:
        assert (site / "api" / f"{m}.html").is_file(), m
    assert not [m for m in modules if any(p.startswith("_") for p in m.split("."))]

    loop = site / "api" / "mmftc.sim.loop.html"
    assert 'id="mmftc.sim.loop.simulate"' in loop.read_text(encoding="utf-8")
    assert _first_sentence(mmftc.simulate) in _text(loop)
    # the public API's page shows what mmftc re-exports
    assert _first_sentence(mmftc.simulate) in _text(site / "api" / "mmftc.html")

    page = site / "api" / "mmftc.control.lqr_mpc.html"
    assert 'id="mmftc.control.lqr_mpc.LQRMPC"' in page.read_text(encoding="utf-8")
    assert _first_sentence(lqr_mpc.LQRMPC) in _text(page)
    assert _first_sentence(lqr_mpc) in _text(page)


def test_nothing_is_fetched_from_elsewhere(site):
    site, _ = site
    for page in site.rglob("*.html"):
        s = page.read_text(encoding="utf-8")
        assert not re.search(r"<(script|link)\b[^>]*(src|href)=\"(https?:)?//", s), page


def test_used_folder_refused_without_force(tmp_path):
    (tmp_path / "keep.txt").write_text("mine")
    r = _run("--out", tmp_path)
    assert r.returncode == 2
    assert "already holds results" in r.stderr and "--force" in r.stderr
    assert (tmp_path / "keep.txt").read_text() == "mine"


def test_missing_mkdocs_is_one_line(monkeypatch, capsys):
    spec = importlib.util.spec_from_file_location("_docs_script", SCRIPT)
    docs = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(docs)
    monkeypatch.setattr(docs.importlib.util, "find_spec", lambda name: None)
    assert docs.build(str(ROOT / "build" / "never"), False) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "pip install -e .[docs]" in err[0]
