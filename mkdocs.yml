site_name: quadformation
site_description: Multi-agent quadrotor formation flight for reinforcement learning
strict: true
theme:
  name: material
nav:
  - Home: index.md
  - Install: install.md
  - Environment (formation_v0): env.md
  - TorchRL (batched env): torchrl.md
  - BenchMARL (task family): benchmarl.md
  - RLlib (multi-agent PPO): rllib.md
  - Stable-Baselines3 and SuperSuit: sb3.md
  - Ray (benchmarks on a cluster): ray.md
  - Scenarios: scenarios.md
  - Communication faults: faults.md
  - The expert across a family: family.md
  - Reproduction of the paper: reproduction.md
  - Policy benchmark: benchmark.md
  - Performance: performance.md
  - Architecture: architecture.md
  - API reference: api.md
hooks:
  - docs/hooks.py
plugins:
  - search
  - mkdocstrings:
      handlers:
        python:
          paths: [src]
          options:
            docstring_style: google
            # Sphinx roles (:func:`x`) in the docstrings become plain code.
            extensions:
              - docs/hooks.py:SphinxRoles
            show_source: false
            show_root_heading: true
            heading_level: 3
markdown_extensions:
  - tables
  - admonition
  - toc:
      permalink: true
