# The documentation site: pip install -e '.[docs]' && mkdocs build --strict (or mkdocs serve).
# Offline-safe: no web fonts, no CDN, no analytics: the built site loads nothing from the web
# (tests/test_docs.py checks). Pages are plain .html files (use_directory_urls: false), so the
# site reads from the file system too; its search needs it served (mkdocs serve, or
# python -m http.server -d site). Material's offline plugin is left out: it would add a script
# from unpkg.com for file:// search.
site_name: jaxgrasp
site_description: Force- and time-optimal trajectory planning for dual-arm unilateral cooperative grasping, in JAX
docs_dir: docs
site_dir: site
strict: true
use_directory_urls: false

validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn

exclude_docs: |
  _hooks/

hooks:
  - docs/_hooks/cli.py

theme:
  name: material
  font: false
  features:
    - navigation.sections
    - navigation.top
    - content.code.copy
    - toc.follow
  palette:
    - scheme: default
      primary: indigo

plugins:
  - search
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: [.]
          options:
            docstring_style: google
            docstring_options:
              warn_unknown_params: false
              warn_missing_types: false
            show_source: false
            show_root_heading: true
            show_root_full_path: true
            show_symbol_type_heading: true
            show_symbol_type_toc: true
            members_order: source
            filters: ["!^_"]
            show_if_no_docstring: false
            show_signature_annotations: false
            separate_signature: true
            merge_init_into_class: true
            heading_level: 2

markdown_extensions:
  - admonition
  - attr_list
  - tables
  - toc:
      permalink: true
  - pymdownx.details
  - pymdownx.highlight
  - pymdownx.superfences
  - pymdownx.snippets:
      base_path: ["."]
      check_paths: true

nav:
  - Home: index.md
  - Getting started: getting-started.md
  - Concepts:
      - The model and its conventions: model.md
      - The optimal control problem: ocp.md
      - The solver and its statuses: solver.md
      - The compile cache: cache.md
  - Guides:
      - A plan and its check: guides/plan.md
      - Sweeps: guides/sweep.md
      - Gradients through the optimum: guides/gradients.md
      - Path optimisation: guides/pathopt.md
      - The bound and the minimal μ: guides/bound.md
      - The Pareto front: guides/front.md
      - Robust plans: guides/robust.md
      - Rollouts and the campaign: guides/rollout.md
      - Writing a scenario from poses: guides/path-fit.md
      - Benchmarks: guides/benchmarks.md
  - Reference:
      - Scenario format: scenario-format.md
      - Robust plans, exact and sampled: robust.md
      - Command line: cli.md
      - Development, layout and tests: development.md
      - API:
          - jaxgrasp: api/index.md
          - model: api/model.md
          - ocp: api/ocp.md
          - nlp: api/nlp.md
          - planning: api/planning.md
          - bound: api/bound.md
          - reference: api/reference.md
          - sim: api/sim.md
          - studies: api/studies.md
          - runtime: api/runtime.md
