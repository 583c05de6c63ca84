# The documentation site: `make docs` (mkdocs build --strict: a warning, such as a broken link, fails it).
site_name: harness
site_description: A benchmark-and-leaderboard harness for behaviour cloning
docs_dir: docs
site_dir: site
use_directory_urls: false   # the built site opens from the file system, without a server
strict: true
theme:
  name: material
  font: false               # no web fonts: the site is read offline
  features:
    - navigation.sections
    - content.code.copy
plugins:
  - search
markdown_extensions:
  - tables
  - admonition
  - attr_list
  - md_in_html
  - toc:
      permalink: true
  - pymdownx.highlight
  - pymdownx.superfences
  - pymdownx.snippets:       # README.md's "where the paper is silent" table, one source
      base_path: [.]
      check_paths: true
validation:
  nav:
    omitted_files: info       # the leaderboard's per-table pages are reached from its index, not the nav
    not_found: warn
  links:
    not_found: warn
    anchors: warn
    absolute_links: warn
    unrecognized_links: warn
exclude_docs: |
  leaderboard/index.html
nav:
  - Home: index.md
  - Getting started: getting-started.md
  - Suites:
      - Claw: suites/claw.md
      - Kitchen: suites/kitchen.md
      - Aim (video game): suites/aim.md
      - Timing: suites/timing.md
      - Grid world: suites/gridworld.md
  - Methods: methods.md
  - Metrics: metrics.md
  - Results and leaderboard:
      - Results and the reference export: results.md
      - Leaderboard: leaderboard/index.md
  - Extending: extending.md
  - Running on a cluster: cluster.md
  - Faults and resume: faults.md
  - Benchmarks: benchmarks.md
  - Reproducibility: reproducibility.md
