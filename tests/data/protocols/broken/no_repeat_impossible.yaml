# no_repeat cannot hold with one condition per block.
# expect: 19:3: design.no_repeat: impossible in block 1: wood/linear/L4 occurs 3 times in 4 trials
format: vibrotex-protocol/1
study:
  name: broken-example
display:
  refresh_hz: 3000.0
  velocity_mm_s: 50.0
textures:
  - id: wood
    synthetic: wood
    seed: 1
conditions:
  linear:
    levels: [4]
controls:
  per_texture: 1
design:
  repetitions: 3
  blocks: none
randomisation:
  seed: 7
