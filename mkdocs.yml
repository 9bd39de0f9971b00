# The documentation site: `mkdocs build --strict` (CI's fast tier builds it: tests/test_docs.py). Pages are
# Markdown under docs/; the configuration reference, the changelog and the benchmark index are included from
# the files that own them, and the API reference is generated from the docstrings (mkdocstrings).
site_name: vlaprobe
site_description: What does a frozen robot policy already know about success, and can it choose better actions?
docs_dir: docs
site_dir: site
strict: true
theme:
  name: material
  features:
    - navigation.sections
    - navigation.top
    - content.code.copy
    - search.highlight
plugins:
  - search
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: [src]
          options:
            docstring_style: sphinx
            show_source: false
            show_root_heading: true
            members_order: source
            filters: ["!^_"]
            heading_level: 2
markdown_extensions:
  - admonition
  - tables
  - toc:
      permalink: true
  - pymdownx.details
  - pymdownx.superfences
  - pymdownx.snippets:
      base_path: ["."]
      check_paths: true
validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn
nav:
  - Home: index.md
  - Getting started: getting-started.md
  - The protocol, stage by stage: protocol.md
  - Configuration: configuration.md
  - Artifacts and their contracts: artifacts.md
  - Online selection: online.md
  - The learned policy: learned.md
  - VLAs and the paper config: vla.md
  - Cluster (SLURM): cluster.md
  - Faults and what each error means: faults.md
  - Performance: performance.md
  - Results:
      - results/index.md
      - Default run: results/default/index.md
      - Scorer diagnostic, grown: results/diagnostic/index.md
  - API reference:
      - reference/index.md
      - Simulator: reference/sim.md
      - Policies and VLAs: reference/policies.md
      - Rollouts and episodes: reference/rollouts.md
      - Backbones and features: reference/features.md
      - Probes and shortcut controls: reference/probes.md
      - Online selection: reference/online.md
      - Statistics: reference/stats.md
      - Storage: reference/storage.md
      - Reporting: reference/reporting.md
      - Configuration: reference/config.md
      - Runtime: reference/runtime.md
  - Benchmarks: benchmarks.md
  - Changelog: changelog.md
