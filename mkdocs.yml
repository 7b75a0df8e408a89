# The manual: `make docs` builds it into site/ (mkdocs build --strict, as the test suite does)
site_name: harness, a flight co-simulation harness for inertial navigation
docs_dir: docs
site_dir: site
strict: true
theme:
  name: material
  features: [navigation.sections, navigation.top, content.code.copy, search.highlight]
plugins:
  - search
  - mkdocstrings:
      handlers:
        python:
          paths: [.]
          options:
            show_source: false
            show_root_heading: true
            heading_level: 3
            docstring_style: sphinx
            members_order: source
  - mkdocs-jupyter:
      execute: false
      include: ["tutorials/*.ipynb"]
markdown_extensions:
  - tables
  - admonition
  - toc: {permalink: true}
  - pymdownx.highlight
  - pymdownx.superfences
nav:
  - Home: index.md
  - Getting started: getting-started.md
  - Tutorials:
      - Your first run, from Python: tutorials/first-run.ipynb
      - An outage, three IMU grades: tutorials/outage-grades.ipynb
      - Your own navigator: tutorials/own-navigator.ipynb
  - Capabilities:
      - Writing a scenario: scenarios.md
      - Sensor models: sensors.md
      - A realistic sky and tight coupling: sky.md
      - "Integrity: faults, RAIM, protection levels": integrity.md
      - Aiding sensors: aiding.md
      - Bring your own data: data.md
      - Monte Carlo campaigns: montecarlo.md
      - Navigation in the loop, routes and RNP: loop.md
      - ArduPilot in the loop: ardupilot.md
      - Watching a run (MAVLink): mavlink.md
      - Reproducing Li & Landry: paper.md
      - Bad input and faults: bad-input.md
      - How well it closes, CI: closure.md
      - Speed: speed.md
      - Not yet here: limits.md
  - Python:
      - Python API: api.md
      - Your own navigator: plugins.md
  - Inside: architecture.md
