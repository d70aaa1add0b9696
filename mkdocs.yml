# The documentation site: `mkdocs build --strict` (CI), `mkdocs serve` (local preview).
# Install with `pip install -e ".[docs]"`. Pages under docs/; tables marked
# `<!-- generated: NAME -->` are filled in at build time by docs/hooks/generated.py from the code
# (mission schema, topic table, command line, controller registry), never typed by hand.
# Adding a page: put the Markdown file under docs/ (in the section's folder) and add one line to
# `nav` below, in the section it belongs to.
site_name: tiltrotor-sitl
site_description: >-
  Software-in-the-loop flight stack for a tilt-rotor UAV carrying a suspended load: the Santos (2018)
  plant and MPCs, a PX4-like MAVLink autopilot, a companion process, Zenoh telemetry, MCAP logs.
docs_dir: docs
site_dir: site
strict: true

theme:
  name: material
  features:
    - navigation.sections
    - navigation.indexes
    - navigation.top
    - navigation.footer
    - content.code.copy
    - search.highlight
  palette:
    - scheme: default
      toggle: {icon: material/brightness-7, name: dark mode}
    - scheme: slate
      toggle: {icon: material/brightness-4, name: light mode}

hooks:
  - docs/hooks/generated.py

exclude_docs: |
  hooks/
  results/generate.py
  results/raw/

markdown_extensions:
  - admonition
  - attr_list
  - def_list
  - footnotes
  - md_in_html
  - tables
  - toc:
      permalink: true
  - pymdownx.details
  - pymdownx.superfences
  - pymdownx.highlight:
      anchor_linenums: true

validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn

nav:
  - Home: index.md
  - Getting started: getting-started.md
  - Command line: cli.md
  - The model: model.md
  - Controllers:
      - controllers/index.md
      - The controller contract: controllers/contract.md
      - Chapter 3 tracking MPCs: controllers/tracking.md
      - Economic MPC (4.1): controllers/economic.md
      - Tube MPCs (4.2, 4.3): controllers/tube.md
      - Inner loop and cascade (App. B): controllers/inner-loop.md
      - Obstacles, body points, collisions: obstacles.md
  - Missions:
      - missions/index.md
      - Schema reference: missions/schema.md
      - QGroundControl plans: missions/qgc.md
  - SITL:
      - sitl/index.md
      - The autopilot: sitl/autopilot.md
      - Companion and tiltrotor sitl: sitl/companion.md
      - MAVSDK examples: sitl/examples.md
      - Ground stations: sitl/ground-stations.md
      - Parameters: sitl/parameters.md
      - Several vehicles, sticks, link loss: sitl-multi.md
      - QGroundControl's connect sequence: qgroundcontrol.md
      - Combination matrix: sitl/matrix.md
      - Robustness (bad packets, failing telemetry): sitl/robustness.md
  - Telemetry:
      - telemetry/index.md
      - Recording, replay, reports: telemetry/recording.md
      - Foxglove, live view and map: visualisation.md
      - ULog export: ulog.md
  - Campaigns (robustness, Dask): campaigns.md
  - Results against the thesis:
      - results/index.md
      - Chapter 3: results/chapter3.md
      - Chapter 4: results/chapter4.md
      - Step times: results/timing.md
      - Performance (issue 15): performance.md
      - Earlier measurements: results/earlier.md
  - Decisions: decisions.md
  - Combination matrix: matrix.md
  - Tests audit: tests-audit.md
  - Changelog: changelog.md
