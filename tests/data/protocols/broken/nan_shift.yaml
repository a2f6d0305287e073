# b0 must be finite.
# expect: 17:19: conditions.threshold.shift_db[1]: must be a finite number, got nan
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
    shift_db: [0, .nan]
design:
  repetitions: 2
randomisation:
  seed: 7
