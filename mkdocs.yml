# The guides (docs/*.md) and the API reference as one HTML site.
# Build it with `python3 scripts/docs.py --out DIR` (DIR/index.html is the front page).
# The front page, the API pages (one per public module of mmftc) and the nav are generated at
# build time by scripts/_mkdocs_hooks.py, which also leaves out the files of docs/results/ that no
# guide links (command outputs); nothing is written into docs/ and nothing is downloaded.
site_name: mmftc
site_description: Multiple-model fault-tolerant control of distributed-drive electric vehicles
docs_dir: docs
site_dir: build/docs
use_directory_urls: false        # plain files: the site reads from a folder without a server

theme:
  name: mkdocs                   # mkdocs' own theme: no extra package
  highlightjs: false             # no script from elsewhere
  navigation_depth: 3

# docs/results/ holds command outputs; only figures can be pages' content (its .md and .html are
# outputs, not guides).  The hook then drops every file there that no guide links or shows.
exclude_docs: |
  results/**
  !results/**/*.png
  !results/**/*.svg

hooks:
  - scripts/_mkdocs_hooks.py

markdown_extensions:
  - toc:
      permalink: true
  - tables
  - fenced_code
  - admonition

plugins:
  - search
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: [src]
          options:
            docstring_style: numpy
            show_root_heading: false
            show_root_toc_entry: false
            show_source: false
            show_submodules: false
            members_order: source
            heading_level: 2
            show_signature_annotations: true
            separate_signature: false    # true would format each signature with black or ruff, slowly
            filters: ["!^_[^_]", "!^__all__$"]
            merge_init_into_class: true
            show_if_no_docstring: true
