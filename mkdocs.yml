# The vibrotex documentation site: `make docs` builds it into site/; `make test` builds it with
# --strict, so a broken link, a missing page or a failing generator fails the tests.
site_name: vibrotex
site_description: >-
  Psychophysics of compressed vibrotactile textures (Okamoto & Yamada, IEEE ToH 2013), made into
  software.
docs_dir: docs
strict: true

theme:
  name: material
  features:
    - navigation.sections
    - navigation.indexes
    - content.code.copy
  palette:
    - scheme: default

# docs/hooks.py fills in the generated parts of pages (command line, schemas, benchmarks).
hooks:
  - docs/hooks.py

exclude_docs: |
  /hooks.py
  /benchmarks/*.json

validation:
  nav:
    omitted_files: warn
    not_found: warn
  links:
    not_found: warn
    anchors: warn
    unrecognized_links: warn

markdown_extensions:
  - admonition
  - attr_list
  - tables
  - toc:
      permalink: true
  - pymdownx.superfences
  - pymdownx.details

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
            show_root_full_path: true
            members_order: source
            filters: ["!^_"]
            show_signature_annotations: true
            separate_signature: true
            merge_init_into_class: true
            heading_level: 2

nav:
  - Home: index.md
  - Tutorial:
      - The demo: tutorial/demo.md
      - A first participant: tutorial/first-participant.md
      - A keyboard session: tutorial/keyboard-session.md
  - How-to guides:
      - Write a protocol: how-to/protocols.md
      - Use real hardware: how-to/hardware.md
      - Drive WAV actuators: how-to/wav.md
      - Resume a session: how-to/resume.md
      - Detection thresholds: how-to/thresholds.md
      - Measure your own thresholds: how-to/measure-thresholds.md
      - Fuzz vibrotex: how-to/fuzzing.md
      - Import ratings from other software: how-to/import-ratings.md
  - Reference:
      - Command line: reference/cli.md
      - Protocol format: reference/protocol.md
      - Data files and schemas: reference/data-files.md
      - Texture files: reference/textures.md
      - The .vtc format: reference/vtc.md
      - Wire protocol: wire-protocol.md
      - Contracts: CONTRACTS.md
      - API:
          - reference/api/index.md
          - Codec: reference/api/codec.md
          - Display: reference/api/display.md
          - Protocol: reference/api/protocol.md
          - Session: reference/api/session.md
          - Psychophysics: reference/api/psychophysics.md
          - Analysis: reference/api/analysis.md
          - Core: reference/api/core.md
  - Explanation:
      - How it fits together: explanation/design.md
      - The codec: explanation/codec.md
      - "The codec at the limit: rate against quality": explanation/codec-limits.md
      - Synthetic textures: explanation/textures.md
      - The display: explanation/display.md
      - Sessions and storage: explanation/sessions.md
      - The simulated participant: explanation/observer.md
      - The statistics: explanation/statistics.md
      - Untrusted input: explanation/untrusted-input.md
      - Known limitations: explanation/limitations.md
  - Benchmarks:
      - benchmarks/index.md
      - Codec: benchmarks/codec.md
      - Rate against quality: benchmarks/ratequality.md
      - Display link: benchmarks/device.md
      - Stimulus preparation: benchmarks/stimuli.md
      - Analysis: benchmarks/analysis.md
      - Firmware: benchmarks/firmware.md
      - Threshold accuracy: benchmarks/thresholds.md
      - Speed around the codec: benchmarks/speed.md
  - Demo results: demo-results.md
  - Dependencies: dependencies.md
  - Citing vibrotex: citing.md
