site_name: torchskin
site_description: Differentiable light-scattering models of skin and layered materials, in PyTorch.
repo_name: torchskin
docs_dir: docs
exclude_docs: |
  hooks/
strict: true
validation:
  links:
    anchors: warn

theme:
  name: material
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
            extensions:
              - docs/hooks/griffe_examples.py:ExampleSections
            docstring_style: google
            docstring_options:
              # "a, b: …" documents related arguments together, and most tensors carry their
              # shapes in prose rather than annotations: neither is an error here
              warn_unknown_params: false
              warn_missing_types: false
            show_source: false
            show_root_heading: true
            show_signature_annotations: true
            separate_signature: true
            members_order: source
            heading_level: 2
            merge_init_into_class: true
            show_if_no_docstring: false

markdown_extensions:
  - admonition
  - pymdownx.details
  - pymdownx.superfences
  - pymdownx.snippets:
      base_path: [.]
      check_paths: true
  - pymdownx.highlight
  - pymdownx.arithmatex:
      generic: true
  - tables
  - toc:
      permalink: true

nav:
  - Home: index.md
  - User guide:
      - Models: guide/models.md
      - Fitting: guide/fitting.md
      - Measured materials: guide/materials.md
      - Capture: guide/capture.md
      - Alignment: guide/alignment.md
      - Face study: guide/faces.md
      - Parameter maps: guide/maps.md
      - Training and the layer: guide/training.md
      - Sweeps and Ray: guide/sweeps.md
  - Conventions: conventions.md
  - Data guide: data.md
  - Results: results.md
  - Changelog: changelog.md
  - API reference:
      - Core types: api/core.md
      - optics: api/optics.md
      - geometry: api/geometry.md
      - models: api/models.md
      - fitting: api/fitting.md
      - data: api/data.md
      - capture: api/capture.md
      - align: api/align.md
      - faces: api/faces.md
      - studies: api/studies.md
      - training: api/training.md
      - layers: api/layers.md
      - sweep: api/sweep.md
      - maps: api/maps.md
