# The documentation site: the topic pages of docs/ and an API reference generated from the
# docstrings by mkdocstrings (griffe). Build it strictly (every warning an error):
#   pip install -e ".[docs]" && mkdocs build --strict
site_name: lietraj
site_description: Differentiable SO(3)/SE(3) maps, rotation splines and rotation averaging for JAX
docs_dir: docs
site_dir: site
validation:
  anchors: warn  # a link to a heading that does not exist fails the strict build
  omitted_files: warn  # so does a page of docs/ missing from the nav
theme:
  name: mkdocs
  navigation_depth: 3
nav:
  - Home: index.md
  - Topics:
      - The mathematics: design.md
      - Splines: splines.md
      - Smoothing: smoothing.md
      - Evaluation: evaluation.md
      - Video: video.md
      - Migrating: migrating.md
      - Testing: testing.md
      - Validation: validation.md
      - Bad input: bad_input.md
      - Compile time: compilation.md
      - Memory: memory.md
      - Scale: scale.md
  - API reference:
      - lie: api/lie.md
      - splines: api/splines.md
      - smoothing: api/smoothing.md
markdown_extensions:
  - toc:
      permalink: true
      # GitHub's heading anchors, so that links between pages work on GitHub and here.
      slugify: !!python/object/apply:pymdownx.slugs.slugify {kwds: {case: lower}}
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
              # The docstrings give shapes in prose, not types; grouped names (`a, b:`)
              # and dataclass fields are checked against the signatures by
              # tests/test_api_reference.py instead.
              warn_missing_types: false
              warn_unknown_params: false
            show_source: false
            show_root_heading: true
            show_root_full_path: true
            heading_level: 2
            members_order: source
            filters: ["!^_"]
            show_signature_annotations: false
            separate_signature: true
            merge_init_into_class: true
            show_if_no_docstring: true
