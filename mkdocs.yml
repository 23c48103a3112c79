# The documentation site: `mkdocs build --strict` (make docs) builds it offline into site/.
site_name: useek
site_description: Unsupervised SE(3)-equivariant 3D keypoints for one-shot, generalizable manipulation
repo_url: https://github.com/useek/useek
docs_dir: docs
site_dir: site
strict: true
theme:
  name: material
  features:
    - navigation.sections
    - navigation.indexes
    - content.code.copy
  palette:
    scheme: default
hooks:
  - scripts/mkdocs_hooks.py
plugins:
  - search
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: [src]
          options:
            show_root_heading: true
            show_source: false
            docstring_style: google
            members_order: source
            show_if_no_docstring: false
            filters: ["!^_"]
            heading_level: 2
markdown_extensions:
  - admonition
  - tables
  - toc:
      permalink: true
  - pymdownx.superfences
  - pymdownx.snippets:
      base_path: ["."]
      check_paths: true
validation:
  omitted_files: info
  absolute_links: warn
  unrecognized_links: info
  anchors: warn
nav:
  - Home: index.md
  - Getting started: getting-started.md
  - Concepts: concepts.md
  - Tutorials:
      - Your own category: tutorials/own-category.md
      - From depth frames to a grasp: tutorials/depth-frames-to-grasp.md
      - "Simulation: your own objects and tasks": tutorials/simulation.md
      - Reproducing the paper's tables: tutorials/reproduce-paper.md
      - Training at scale: tutorials/training-at-scale.md
  - Results:
      - results/index.md
      - Status: status.md
      - Keypoint table and teacher seeds: findings/keypoints.md
      - Shipped and retrained students: findings/shipped-students.md
      - Pick and place, closed loop: findings/pick-and-place.md
      - Pick and place before the closed loop: findings/pick-and-place-open-loop.md
      - Slip and contact tuning: findings/slip-and-contact.md
      - Neural Descriptor Fields: findings/ndf.md
      - Robustness: findings/robustness.md
  - Reference:
      - Command line: reference/cli.md
      - Data formats: reference/data-formats.md
      - Code layout: reference/layout.md
      - Python API:
          - reference/api/index.md
          - Detector: reference/api/detector.md
          - Data: reference/api/data.md
          - Geometry: reference/api/geometry.md
          - Models: reference/api/models.md
          - Evaluation: reference/api/evaluation.md
          - Manipulation: reference/api/manipulation.md
          - Perception: reference/api/perception.md
          - Robot: reference/api/robot.md
          - Simulation: reference/api/sim.md
          - Training and pipeline: reference/api/training.md
          - Executors (local, Ray): reference/api/executors.md
          - Views (Rerun): reference/api/views.md
  - Development: development.md
  - Changelog: changelog.md
