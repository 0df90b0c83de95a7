# The API reference and the docs pages, built offline by `make docs` into site/ (git ignores it); --strict: a broken
# link, a missing anchor or a docstring reference that names nothing fails the build (docs/griffe_sphinx_roles.py).
site_name: lfnet
site_description: Light fields of volume data by ray casting one reference view and backward warping
docs_dir: docs
site_dir: site
strict: true
use_directory_urls: false  # site/index.html opens from the disk, no server needed
theme:
  name: mkdocs  # bundled with mkdocs: nothing is fetched at build time
exclude_docs: |
  *.py
  examples/
  results/
  !results/mask.md
nav:
  - Home: index.md
  - Python API: api.md
  - API reference: reference.md
  - Architecture: architecture.md
  - Conventions: conventions.md
  - Real studies: real_data.md
  - Limits and warnings: stability.md
  - Live in the browser: serve.md
  - Predicted error and planner: planner.md
  - Data sets: datasets.md
  - Training: training.md
  - Evaluation: evaluation.md
  - Benchmarks: benchmarks.md
  - The learned mask (results): results/mask.md
validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn
  not_found: warn
markdown_extensions:
  - toc:
      permalink: true
  - tables
  - fenced_code
  - admonition
plugins:
  - search
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: [.]
          options:
            docstring_style: google
            docstring_options:
              # lfnet documents related arguments together ("rows, cols: ...") and takes types from the signature
              warn_missing_types: false
              warn_unknown_params: false
            show_source: false
            show_root_heading: true
            show_root_full_path: false
            show_symbol_type_heading: true
            heading_level: 3
            members_order: source
            filters: ["!^_"]
            merge_init_into_class: true
            show_if_no_docstring: false
            separate_signature: true
            signature_crossrefs: true
            extensions:
              - docs/griffe_sphinx_roles.py:SphinxRoles
