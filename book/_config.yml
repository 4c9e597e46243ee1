# Jupyter Book 1.x configuration. Build from the repository root:
#   jupyter-book build . --config book/_config.yml --toc book/_toc.yml -W
# (or `make book`, which also sets up .venv). Paths below are relative to the repository root.

title: "Combining Classical Algorithms and Deep RL Agents: XLVIN and CNAP, rebuilt"
author: The cnaplib course
copyright: "2025"
logo: ""

only_build_toc_files: true
exclude_patterns:
  - .venv
  - _build
  - "**/_build"
  - results
  - tests
  - benchmarks
  - cnaplib
  - .ci
  - .git
  - .pytest_cache
  - .jupyter_cache
  - "**.ipynb_checkpoints"
  - README.md
  - book/_ext
  - Thumbs.db
  - .DS_Store

execute:
  # Every notebook is executed on every build, in the quick budget (the Makefile sets
  # CNAP_BUDGET=quick). `cache` would reuse outputs across builds; `force` keeps the book honest.
  execute_notebooks: force
  timeout: 600            # seconds per cell
  allow_errors: false
  exclude_patterns: []
  run_in_temp: false      # a notebook runs in its own folder
  stderr_output: show

parse:
  myst_enable_extensions:
    - amsmath
    - colon_fence
    - dollarmath
    - substitution

bibtex_bibfiles:
  - book/references.bib

html:
  use_edit_page_button: false
  use_repository_button: false
  use_issues_button: false
  use_multitoc_numbering: true
  home_page_in_navbar: true
  extra_footer: "Built offline from the notebooks in <code>notebooks/</code> with <code>make book</code>."
  comments:
    hypothesis: false
    utterances: false
  analytics:
    google_analytics_id: ""

launch_buttons:
  notebook_interface: classic
  binderhub_url: ""
  jupyterhub_url: ""
  thebe: false
  colab_url: ""
  deepnote_url: ""

repository:
  url: ""
  path_to_book: ""
  branch: main

sphinx:
  local_extensions:
    # Serves MathJax from the installed django-static-mathjax package instead of a CDN.
    # (The path is relative to this file's folder.)
    local_mathjax: _ext
    # Labels the bibliography "[Deac et al., 2021]", like the author-year citations.
    author_year_bib: _ext
  config:
    html_show_copyright: false
    html_show_sphinx: false
    bibtex_reference_style: author_year
    bibtex_default_style: plain_author_year
    # myst-nb's defaults would fetch require.js from a CDN for widget outputs; we have none.
    nb_ipywidgets_js: {}
