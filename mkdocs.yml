# The documentation site: `mkdocs build --strict` (tests/test_docs.py builds it in CI).
# docs/hooks.py generates the kernel reference from the kernel declarations and points the
# snippet includes (--8<-- "pipelines/volume.yaml") at the repository root.
site_name: cartpipe
site_description: Cartilage geometry from scanned joint surfaces
docs_dir: docs
theme:
  name: mkdocs
  navigation_depth: 3
# The hook and the example kernel folder are sources, not pages.
exclude_docs: |
  hooks.py
  examples/
hooks:
  - docs/hooks.py
markdown_extensions:
  - toc:
      permalink: true
  - tables
  - admonition
  - pymdownx.superfences
  - pymdownx.snippets:
      check_paths: true
validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn
nav:
  - Overview: index.md
  - Guide:
      - Getting started: getting-started.md
      - Pipelines: pipelines.md
      - Command line: cli.md
      - Python API: python-api.md
      - Writing a kernel: writing-kernels.md
      - Troubleshooting: troubleshooting.md
      - Installing: installing.md
  - Methods:
      - Units and loading: methods/units.md
      - Components and parts: methods/components.md
      - Repair: methods/repair.md
      - Hole filling: methods/hole-filling.md
      - Denoising: methods/denoise.md
      - Normals at scale: methods/normals-at-scale.md
      - Distance: methods/distance.md
      - Trimming: methods/trimming.md
      - Stitching: methods/stitching.md
      - Volume, area, mean thickness: methods/volume-area.md
      - Thickness of open scans: methods/thickness.md
      - Thickness of closed solids: methods/solid-thickness.md
      - Contact area: methods/contact.md
      - Transform and align: methods/transform-align.md
      - Thickness maps: methods/render-map.md
      - Precision statistics: methods/precision.md
  # The kernel reference (kernels/) is appended here by docs/hooks.py.
  - Studies:
      - Synthetic specimens: synth.md
      - Precision studies: precision-app.md
      - Benchmarks: benchmarks.md
  - Development: development.md
