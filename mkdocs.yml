# The documentation site: `make docs` (figures by docs/gen_figures.py, then mkdocs build --strict).
site_name: superr
site_description: Sensitivity-aware, chance-constrained trajectory optimisation and MPC (SupeR-MPC)
site_dir: site
docs_dir: docs
exclude_docs: |
  *.py
  __pycache__/

theme:
  name: material
  features:
    - navigation.sections
    - navigation.top
    - navigation.footer
    - content.code.copy
    - search.suggest
  palette:
    primary: deep orange
    accent: blue

hooks:
  - docs/hooks.py   # the API reference must cover every module of superr/ (a warning otherwise);
                    # MathJax served from the site itself (copied from django-static-mathjax)

# MathJax 3: the configuration, then the script (both served by this site: nothing is fetched
# from elsewhere when a page is read)
extra_javascript:
  - javascripts/mathjax-config.js
  - javascripts/mathjax/tex-svg.js

# strict mode (make docs) turns every one of these warnings into a failed build
validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn

markdown_extensions:
  - admonition
  - attr_list
  - md_in_html
  - tables
  - toc:
      permalink: true
  - pymdownx.arithmatex:   # maths: $...$, $$...$$, rendered by the bundled MathJax
      generic: true
  - pymdownx.details
  - pymdownx.highlight
  - pymdownx.superfences
  - pymdownx.snippets:
      base_path: [.]
      check_paths: true

plugins:
  - search
  - autorefs
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: [.]
          options:
            extensions:
              - docs/griffe_rst.py:RstRoles   # Sphinx roles -> cross-references
            docstring_style: numpy
            docstring_section_style: table
            show_source: false
            show_root_heading: true
            show_root_full_path: true
            show_symbol_type_heading: true
            show_symbol_type_toc: true
            heading_level: 2
            members_order: source
            merge_init_into_class: true
            separate_signature: true
            show_signature_annotations: true
            signature_crossrefs: true
            filters: ["!^_"]

nav:
  - Home: index.md
  - Getting started: getting-started.md
  - Concepts: concepts.md
  - Experiments:
      - experiments/index.md
      - Toy (§VII-A): experiments/toy.md
      - Racetrack (§VII-B1): experiments/racetrack.md
      - Obstacle (§VII-B2): experiments/obstacle.md
      - Crossing (Fig. 1): experiments/crossing.md
      - "Beyond the paper: the arm": experiments/arm.md
  - How-to: howto.md
  - Your own robot, end to end: own-robot.md
  - "How-to: robots from a URDF": howto-robots.md
  - "How-to: a joint risk budget": howto-risk.md
  - Architecture: architecture.md
  - API reference:
      - api/index.md
      - Problem and costs: api/problem.md
      - Solver and MPC: api/solver.md
      - Sensitivities, gains, back-offs: api/maths.md
      - Compiled kernels: api/kernels.md
      - Action models: api/actions.md
      - Constraints: api/constraints.md
      - Robots: api/robots.md
      - Uncertainty sources: api/uncertainty.md
      - QP backends: api/qp.md
      - Estimation: api/estimation.md
      - Simulation: api/sim.md
      - Experiments: api/experiments.md
      - Visualisation: api/viz.md
      - Errors, checks and utilities: api/support.md
  - Changelog: changelog.md
