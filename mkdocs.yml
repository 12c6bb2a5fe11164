site_name: uavmec
site_description: Secure computation offloading in NOMA-aided aerial MEC, one shared model, fair comparisons.
docs_dir: docs
strict: true

theme:
  name: material
  features:
    - navigation.sections
    - navigation.top
    - content.code.copy

markdown_extensions:
  - tables
  - admonition
  - toc:
      permalink: true
  - pymdownx.highlight
  - pymdownx.superfences

plugins:
  - search
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: [.]
          options:
            docstring_style: numpy
            show_source: false
            show_root_heading: false
            members_order: source
            heading_level: 2

validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn

nav:
  - Home: index.md
  - The model:
      - The model's rules: model.md
      - The model in code: equations.md
      - Scenarios and plans: scenarios.md
      - Evaluate and the constraints: evaluate.md
  - Methods:
      - The heuristics: baselines.md
      - SCA/BCD: sca.md
      - The lower bound: bound.md
      - "The lower bound: derivation": lower-bound.md
      - The DDPG agent and the safety layer: drl.md
      - The general policy: general.md
  - Studies:
      - Studies: studies.md
      - Statistics: statistics.md
      - Results: results.md
  - Engineering:
      - Reliability: reliability.md
      - Benchmarks: benchmarks.md
      - Development: development.md
      - Mutation testing: mutation.md
  - API reference:
      - api/index.md
      - model.scenario: api/model.scenario.md
      - model.plan: api/model.plan.md
      - model.evaluate: api/model.evaluate.md
      - model.channel: api/model.channel.md
      - model.rates: api/model.rates.md
      - model.computing: api/model.computing.md
      - model.cost: api/model.cost.md
      - solvers.baselines: api/solvers.baselines.md
      - solvers.sca: api/solvers.sca.md
      - solvers.bound: api/solvers.bound.md
      - drl.env: api/drl.env.md
      - drl.ddpg: api/drl.ddpg.md
      - drl.runs: api/drl.runs.md
      - studies.grid: api/studies.grid.md
      - studies.paired: api/studies.paired.md
