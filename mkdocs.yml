# `make docs` builds the site into site/ (offline: no CDN, no remote inventories; open site/index.html).
site_name: simxval
site_description: Cross-validation of robot controllers across physics engines
docs_dir: docs
site_dir: site
use_directory_urls: false  # pages open from the file system, without a web server
strict: true
theme:
  name: mkdocs
  highlightjs: false  # the theme would load highlight.js from a CDN
  navigation_depth: 3
nav:
  - Home: index.md
  - "How-to: pytest on every engine": howto-pytest.md
  - Experiment files: experiments.md
  - Python API: api.md
  - "How-to: add a plant": howto-plant.md
  - "How-to: add a controller": howto-controller.md
  - "How-to: add an engine": howto-engine.md
  - "How-to: your own contact scene": howto-contact.md
  - Architecture: architecture.md
  - Engine facts: engines.md
plugins:
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: [.]
          options:
            docstring_style: google
            show_source: false
            show_root_heading: true
            show_root_full_path: false
            members_order: source
            merge_init_into_class: true
            show_signature_annotations: true
            separate_signature: true  # the name as heading, the signature in a code block under it
            heading_level: 3
            docstring_options:
              # a few docstrings document two parameters in one entry ("q0, qd0: ..."): readable, but not
              # griffe's one-name form
              warn_unknown_params: false
              warn_missing_types: false
markdown_extensions:
  - toc:
      permalink: true
  - admonition
  - tables
