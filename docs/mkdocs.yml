# The user guide: `make guide` builds it (mkdocs --strict) into static/guide/, which `lanechange serve` serves at
# /guide/ (offline: the material theme's fonts are off, so no page asks a CDN for anything).
site_name: lanechange user guide
site_description: POMDP planning with hidden human driver states — simulator, planners, sweeps and visualizer
docs_dir: guide
site_dir: ../static/guide
use_directory_urls: false
strict: true
theme:
  name: material
  font: false
  features:
    - navigation.sections
    - content.code.copy
  palette:
    - scheme: default
      primary: indigo
plugins:
  - search
  - mkdocstrings:
      handlers:
        python:
          paths: [..]
          options:
            show_source: false
            show_root_full_path: false
            docstring_style: google
            show_root_heading: true
            members_order: source
markdown_extensions:
  - tables
  - admonition
  - toc:
      permalink: true
  - pymdownx.superfences
validation:
  links:
    not_found: warn
    anchors: warn
nav:
  - Home: index.md
  - Quickstart: quickstart.md
  - The model and the planners: model.md
  - Reproducing the paper: reproducing.md
  - Experiments at scale: experiments.md
  - The service and its API: service.md
  - The visualizer: visualizer.md
  - Gymnasium and RL: gymnasium.md
  - Command line: cli.md
  - Deployment: deployment.md
  - Reliability: reliability.md
  - Performance: performance.md
  - Architecture and contributing: architecture.md
  - Python API: api.md
