# The docs site: `pip install -e ".[docs]"`, then `mkdocs serve` (http://127.0.0.1:8000) or
# `mkdocs build --strict --site-dir /tmp/site` (tests/test_docs_site.py builds it so in the test suite).
site_name: enclosing-env
site_description: Cooperative target enclosing by unicycle robots (Lan, Yan & Lin 2010) as a multi-agent benchmark
repo_url: https://github.com/enclosing-env/enclosing-env
docs_dir: docs
site_dir: runs/site  # git-ignored; never inside docs/
strict: true
validation:  # a link to a missing page, file or heading fails the strict build
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn

theme:
  name: material
  features:
    - navigation.sections
    - content.code.copy

markdown_extensions:
  - tables
  - toc:
      permalink: true
  - admonition
  - pymdownx.superfences

plugins:
  - search
  - mkdocstrings:
      handlers:
        python:
          paths: [.]
          options:
            docstring_style: null  # the docstrings are prose with ``code``, not Google/NumPy sections
            show_source: false
            show_root_heading: true
            members_order: source
            filters: ["!^_"]
            merge_init_into_class: true

nav:
  - Home: index.md
  - Guide:
      - The model: model.md
      - World models: world_models.md
      - Observation, action, reward: observation.md
      - Metrics: metrics.md
      - Command line: cli.md
      - Adapters: adapters.md
      - Architecture: architecture.md
  - Benchmark:
      - The protocol: protocol.md
      - Leaderboard: leaderboard/leaderboard.md
      - Validation runs: leaderboard/validation.md
      - Test runs: leaderboard/test_runs.md
  - Results:
      - Results: results.md
      - Learned controllers (narrative): rl/learned.md
      - Learners and learning curves: rl/learners.md
      - Robustness: robustness/robustness.md
      - Robustness headline: robustness/headline.md
      - Parameter study: study/study.md
      - Learned controllers: rl/comparison.md
      - BenchMARL learners: rl/benchmarl.md
  - API reference:
      - Environment: api/env.md
      - Configuration: api/config.md
      - World models: api/models.md
      - Controllers: api/policies.md
      - Protocol: api/protocol.md
  - Log:
      - 2026-12-24 benchmark protocol: log/2026-12-24-benchmark-protocol.md
      - 2026-12-24 onboard tuning: log/2026-12-24-onboard-tuning.md
      - 2026-12-24 learners: log/2026-12-24-learners.md
