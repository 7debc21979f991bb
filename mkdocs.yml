# The documentation site: docs/*.md as they are, plus an API reference rendered from the
# NumPy docstrings (mkdocstrings). Build: pip install -e ".[docs]" && mkdocs build --strict
# (strict: a broken link, anchor or API reference fails the build; CI runs it).
site_name: soapy_pwfs
site_description: Polychromatic pyramid wavefront sensor read by an MKID array, in an end-to-end AO loop
docs_dir: docs
site_dir: site
strict: true
exclude_docs: |
  /hooks/
hooks:
  - docs/hooks/sphinx_roles.py

theme:
  name: material
  font: false            # no web fonts: the site reads offline
  features:
    - navigation.sections
    - navigation.top
    - content.code.copy
    - search.highlight

markdown_extensions:
  - tables
  - admonition
  - attr_list
  - pymdownx.superfences
  - pymdownx.details
  # docs/changelog.md includes CHANGELOG.md (one copy); a missing file fails the build.
  - pymdownx.snippets:
      base_path: ["."]
      check_paths: true
  - toc:
      permalink: true
      # GitHub's heading anchors, which the pages' links use (R = 30 -> r--30).
      slugify: !!python/object/apply:pymdownx.slugs.slugify {kwds: {case: lower}}

validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn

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
            show_root_heading: true
            show_root_full_path: false
            show_signature_annotations: true
            separate_signature: true
            members_order: source
            heading_level: 2
            filters: ["!^_"]
            merge_init_into_class: true

nav:
  - Home: index.md
  - User guide:
      - Configuration reference: configuration.md
      - Reproducing the paper: reproducing_the_paper.md
      - Results of record: results.md
      - Runs that stop at a precision: precision.md
      - Inside Soapy: soapy.md
      - Reliability: reliability.md
  - Physics and models:
      - Model choices: model_choices.md
      - Numerical convergence: convergence.md
      - Optical gains: optical_gains.md
      - Modal gains and error budget: error_budget.md
      - Photon stream: photon_stream.md
      - Chromatic dispersion: dispersion.md
      - Broadband MKID: broadband.md
      - Real detectors: detectors.md
      - Detector trade: detector_trade.md
  - Engineering:
      - Design: design.md
      - Architecture: architecture.md
      - Performance: performance.md
      - Releases and CI: release.md
      - Changelog and versions: changelog.md
  - API reference:
      - Overview: api/index.md
      - Pyramids: api/optics.md
      - Detectors: api/detectors.md
      - Simulation: api/simulation.md
      - Configuration: api/config.md
      - Plan and sensors: api/assembly.md
      - Shipped configurations: api/shipped.md
      - Soapy plug-in: api/soapy_plugin.md
