# The documentation site: docs/*.md and the API reference (docs/api/, rendered from the
# docstrings by mkdocstrings). CI builds it with `python -m mkdocs build --strict`; it needs
# no network (no social or privacy plugin, no external assets fetched at build time).
site_name: wmr-jax
site_description: Differentiable JAX simulator of a nonholonomic wheeled mobile robot with SMC / SMC-TD controllers
docs_dir: docs
site_dir: site
theme:
  name: material
  font: false  # the system fonts: the site loads nothing from outside
  features:
    - navigation.sections
    - content.code.copy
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
            filters: ["!^_"]
            merge_init_into_class: true
            show_signature_annotations: false
            separate_signature: true
markdown_extensions:
  - admonition
  - tables
  - toc:
      permalink: true
  - pymdownx.superfences
  - pymdownx.highlight
nav:
  - Home: index.md
  - Guide:
      - Your robot and path: your_robot.md
      - URDF, ROS bags, ros2_control: import.md
      - Tuning: tuning.md
      - Robustness: robustness.md
      - Monte Carlo: montecarlo.md
      - Distributed runs: distributed.md
      - Reproducing the paper: reproduce.md
      - MuJoCo: mujoco.md
      - Extending: extending.md
  - Reference:
      - The model: model.md
      - The actuator: actuator.md
      - Quantities: quantities.md
      - Reliability: reliability.md
      - Architecture: architecture.md
      - Performance: performance.md
      - Performance log: performance_log.md
  - API:
      - Overview: api/index.md
      - wmr_jax: api/wmr_jax.md
      - wmr_jax.controllers: api/controllers.md
      - wmr_jax.model.quantity: api/quantity.md
      - wmr_jax.model.distributions: api/distributions.md
      - wmr_jax.model.robot: api/robot.md
      - wmr_jax.io: api/io.md
      - tuning: api/tuning.md
      - tuning.tuners: api/tuners.md
