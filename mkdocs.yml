# The docs site: `mkdocs build --strict` (bin/test builds it, to a temporary directory), `mkdocs serve` to read it.
site_name: valley-swarm
site_description: Distributed sweep coverage of unknown valleys by networked UAVs (Shi & Qin 2016), over MAVLink
docs_dir: docs
site_dir: site
strict: true

# A broken link, a missing anchor or a page left out of the nav fails the strict build.
validation:
  omitted_files: warn
  not_found: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn

theme:
  name: material
  features:
    - navigation.sections
    - navigation.indexes
    - content.code.copy
    - search.highlight

markdown_extensions:
  - tables
  - admonition
  - toc:
      permalink: true
  - pymdownx.superfences
  - pymdownx.snippets:
      # The README's result.json table is shown on the results page, from the README itself.
      base_path: ["."]
      check_paths: true

plugins:
  - search
  - mkdocstrings:
      handlers:
        python:
          paths: ["."]
          options:
            extensions:
              - tools/griffe_roles.py:SphinxRoles
            # Our docstrings are prose (no Args:/Returns: sections): shown as written, not parsed.
            docstring_style: null
            show_source: false
            show_root_heading: true
            show_root_full_path: true
            heading_level: 2
            members_order: source
            filters: ["!^_"]
            show_signature_annotations: true
            show_symbol_type_heading: true
            show_symbol_type_toc: true

nav:
  - Home: index.md
  - Runs and results: results.md
  - The paper's simulations: paper.md
  - Missions: missions.md
  - Main headings and virtual borders: plan.md
  - The law and how we read it: law.md
  - The in-process engine: engine.md
  - The autopilot stub: stub.md
  - Flying over MAVLink: mavlink.md
  - Field trials: field.md
  - Safety in a real flight: safety.md
  - Faults and failsafes: faults.md
  - Studies: studies.md
  - Benchmarks: benchmarks.md
  - Developing:
      - develop.md
      - API reference:
          - The pure core: api/core.md
          - Files: api/io.md
          - The network: api/network.md
          - Missions: api/mission.md
          - The autopilot stub: api/stub.md
          - The MAVLink edge: api/mavlink.md
          - One UAV: api/node.md
          - The run: api/run.md
          - Studies: api/study.md
