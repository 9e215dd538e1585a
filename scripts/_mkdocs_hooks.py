"""mkdocs hooks (mkdocs.yml ``hooks:``) that add the generated pages to the site.

- ``index.md``: the front page (unless docs/index.md exists): the README's opening paragraph and
  a list of the guides (docs/*.md, each by its first heading) and of the API reference;
- ``api/index.md``: every public module with the first line of its docstring;
- ``api/<module>.md``: one page per public module of mmftc, a ``::: mmftc.xxx`` block that
  mkdocstrings renders from the docstrings (read from the source by griffe: nothing is imported).

docs/results/ holds command outputs (tables, JSON, figures of every run): of it, only the files a
guide links or shows are kept in the site.

A public module is a .py file under src/mmftc no part of whose dotted name starts with ``_``
(a package's ``__init__.py`` is the package's page).  The nav is built here too, so a new module
or guide appears without editing mkdocs.yml.  The pages exist only in the build; nothing is
written into docs/.
"""

from __future__ import annotations

import ast
import posixpath
import re
from pathlib import Path

from mkdocs.structure.files import File

ROOT = Path(__file__).resolve().parent.parent
PACKAGE = ROOT / "src" / "mmftc"


def public_modules() -> list[str]:
    """The dotted names of mmftc's public modules, packages before their modules, sorted."""
    names = []
    for path in sorted(PACKAGE.rglob("*.py")):
        folders = [d for d in [path.parent, *path.parent.parents] if d.is_relative_to(PACKAGE)]
        if not all((d / "__init__.py").exists() for d in folders):
            continue                                   # a folder of files, not a package
        parts = list(path.relative_to(PACKAGE.parent).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts = parts[:-1]
        if any(p.startswith("_") for p in parts):
            continue
        names.append(".".join(parts))
    return sorted(names, key=lambda n: n.split("."))


def _source(module: str) -> Path:
    p = PACKAGE.parent.joinpath(*module.split("."))
    return p / "__init__.py" if p.is_dir() else p.with_suffix(".py")


def summary(module: str) -> str:
    """The first paragraph of a module's docstring, on one line (read, not imported)."""
    try:
        doc = ast.get_docstring(ast.parse(_source(module).read_text(encoding="utf-8")))
    except (OSError, SyntaxError, ValueError):
        doc = None
    return (doc or "").strip().split("\n\n")[0].replace("\n", " ").strip()


def _guides(docs_dir: Path) -> list[tuple[str, str]]:
    """(title, file) of docs/*.md, by file name; the title is the page's first heading."""
    out = []
    for p in sorted(docs_dir.glob("*.md")):
        if p.name == "index.md":
            continue
        m = re.search(r"^# (.+)$", p.read_text(encoding="utf-8"), re.M)
        out.append((m.group(1).strip() if m else p.stem, p.name))
    return out


def _linked(docs_dir: Path) -> set[str]:
    """The files the guides link or show (paths relative to docs/)."""
    out = set()
    for p in docs_dir.glob("*.md"):
        for target in re.findall(r"\]\(\s*<?([^)\s>]+)", p.read_text(encoding="utf-8")):
            target = target.split("#")[0]
            if target and "://" not in target and not target.startswith("mailto:"):
                out.add(posixpath.normpath(target))
    return out


def _page(module: str) -> str:
    return f"# {module}\n\n::: {module}\n"


def _api_index(modules: list[str]) -> str:
    lines = ["# API reference", "",
             "One page per public module of mmftc, generated from the docstrings "
             "(`python3 scripts/docs.py`). The small public API is the package itself, "
             "[mmftc](mmftc.md); [Architecture](../architecture.md) says which layer each module "
             "belongs to and which may import which.", "",
             "| module | what it is |", "| --- | --- |"]
    for m in modules:
        lines.append(f"| [{m}]({m}.md) | {summary(m).replace('|', '&#124;')} |")
    return "\n".join(lines) + "\n"


def _readme_intro() -> str:
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    body = text.split("\n", 1)[1].strip() if text.startswith("# ") else text
    return body.split("\n\n")[0].strip()


def _index(guides: list[tuple[str, str]]) -> str:
    lines = ["# mmftc", "", _readme_intro(), "",
             "The README (in the repository) has the quick start, the command line and the paper's "
             "results; these pages are the guides and the API reference.", "", "## Guides", ""]
    lines += [f"- [{title}]({name})" for title, name in guides]
    lines += ["", "## API reference", "",
              "[Every public module](api/index.md), from its docstrings; the public API is "
              "[mmftc](api/mmftc.md).", ""]
    return "\n".join(lines)


def _nav(modules: list[str], guides, with_index: bool) -> list:
    api: list = [{"Overview": "api/index.md"}]
    groups: dict[str, list] = {}
    for m in modules:
        parts = m.split(".")
        if len(parts) == 1:
            api.append({m: f"api/{m}.md"})
        elif _source(m).name == "__init__.py" or len(parts) > 2:
            groups.setdefault(".".join(parts[:2]), []).append({m: f"api/{m}.md"})
        else:
            api.append({m: f"api/{m}.md"})
    api += [{name: entries} for name, entries in groups.items()]
    nav: list = [{"Home": "index.md"}] if with_index else []
    nav.append({"Guides": [{title: name} for title, name in guides]})
    nav.append({"API reference": api})
    return nav


def on_config(config):
    docs_dir = Path(config["docs_dir"])
    if not config["nav"]:
        config["nav"] = _nav(public_modules(), _guides(docs_dir), True)
    return config


def on_files(files, config):
    docs_dir = Path(config["docs_dir"])
    modules = public_modules()
    linked = _linked(docs_dir)
    for f in list(files):
        if f.src_uri.startswith("results/") and f.src_uri not in linked:
            files.remove(f)
    if not (docs_dir / "index.md").exists():
        files.append(File.generated(config, "index.md", content=_index(_guides(docs_dir))))
    files.append(File.generated(config, "api/index.md", content=_api_index(modules)))
    for m in modules:
        files.append(File.generated(config, f"api/{m}.md", content=_page(m)))
    return files


_ROLE = re.compile(r":(?:func|class|meth|data|mod|attr|obj|exc):(<code>)")
_LITERAL_MARK = re.compile(r"(\S)::(\s*</p>)")


def on_page_content(html, page, config, files):
    """The docstrings' reStructuredText left as it reads in a terminal (``help()``): a role such
    as ``:func:`name``` renders as the code ``name``, and a paragraph's closing ``::`` (a literal
    block follows) as ``:``."""
    return _LITERAL_MARK.sub(r"\1:\2", _ROLE.sub(r"\1", html))
