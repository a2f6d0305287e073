# b0 not finite.
# expect: 17:16: conditions.threshold.shift_db[0]: must be a finite number, got inf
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
    levels: [4, 14]
  threshold:
    shift_db: [.inf, 4]
design:
  repetitions: 2
randomisation:
  seed: 7
