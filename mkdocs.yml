site_name: histmuscle
site_description: Muscle-driven simulation with history-dependent muscle properties
repo_url: https://github.com/histmuscle/histmuscle
edit_uri: ""
theme:
  name: readthedocs
  navigation_depth: 3
markdown_extensions:
  - toc:
      permalink: true
  - tables
  - admonition
  - pymdownx.superfences
plugins:
  - search
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: [.]
          options:
            docstring_style: google
            show_source: false
            show_root_heading: true
            show_root_full_path: true
            members_order: source
            show_signature_annotations: true
            separate_signature: true
            filters: ["!^_"]
            heading_level: 2
nav:
  - Home: index.md
  - Getting started: getting-started.md
  - Guides:
      - Muscle plugins: guides/plugins.md
      - In situ experiments: guides/insitu.md
      - Stretch-shorten cycles: guides/cycles.md
      - The jumper: guides/jumper.md
      - Forward simulation: guides/simulation.md
      - Optimisation: guides/optimisation.md
      - Direct collocation: guides/collocation.md
      - The countermovement-jump study: guides/cmj-study.md
      - OpenSim interop: guides/opensim.md
      - Visualisation: guides/visualisation.md
      - Benchmarks: guides/benchmarks.md
  - Modelling decisions: modelling-decisions.md
  - Command reference: commands.md
  - Glossary and conventions: glossary.md
  - Package layout: layout.md
  - API reference:
      - Muscles: api/muscles.md
      - Maths namespace: api/maths.md
      - Model: api/model.md
      - Simulation: api/simulate.md
      - Experiments: api/experiments.md
      - Optimisation: api/optimize.md
      - Collocation: api/collocation.md
      - Input and output: api/io.md
      - Visualisation: api/viz.md
validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn
