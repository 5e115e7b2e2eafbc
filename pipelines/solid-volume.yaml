name: solid-volume
description: >
  Area and volume of one closed cartilage solid, e.g. from an MRI or CT
  segmentation: scan debris dropped (every substantial part kept: e.g. two
  compartments segmented apart), area, enclosed volume (refused if not closed).
inputs:
  cartilage: {description: "closed cartilage solid", glob: "*cart*"}
params:
  units: {default: mm, description: "units of the input file (mm; cm, in or m are scaled to mm)"}
steps:
  - load: {path: "${cartilage}", units: "${units}", max_extent_mm: 300}
  - drop_debris
  - area
  - volume
results: [area, volume]
