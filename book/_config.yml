# Jupyter Book 1.x (Sphinx). Built from the repository root by `make book`:
#   jupyter-book build . --config book/_config.yml --toc book/_toc.yml -W
title: "Inverse2Forward: forward dynamics from learned inverse dynamics"
author: the i2f-tutorial developers
copyright: "2026"
logo: ""
only_build_toc_files: true
exclude_patterns: [_build, .venv, .git, .pytest_cache, "**/.pytest_cache", .ci, "**/.ipynb_checkpoints", "*.egg-info", i2f_tutorial, tests, benchmarks, results, scripts, README.md]

execute:
  execute_notebooks: cache        # a second build recomputes nothing that did not change
  timeout: 7200                   # per cell, s: the paper-size experiments take minutes
  allow_errors: false
  stderr_output: show
  run_in_temp: false

parse:
  myst_enable_extensions: [amsmath, dollarmath, colon_fence, deflist]

bibtex_bibfiles:
  - book/references.bib

html:
  use_repository_button: false
  use_issues_button: false
  home_page_in_navbar: true

launch_buttons:
  notebook_interface: classic
  binderhub_url: ""
  colab_url: ""

sphinx:
  extra_extensions:
    - sphinx-mathjax-offline
    - sphinx.ext.autodoc
    - sphinx.ext.napoleon
  config:
    nb_execution_raise_on_error: true
    nb_execution_show_tb: true
    nb_render_markdown_format: myst   # tables in display(Markdown(...)) outputs
    bibtex_reference_style: author_year
    autodoc_member_order: bysource
    autodoc_typehints: none
    napoleon_google_docstring: true
    suppress_warnings: ["mystnb.unknown_mime_type"]
    html_show_sourcelink: false
