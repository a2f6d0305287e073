# vibrotex demo protocol: a few conditions and short presentations, so that a simulated
# participant on the emulator finishes a session in well under two minutes.
#   vibrotex protocol preview protocols/demo.yaml --participant P01
# Every value here is "our choice:" (a demonstration, not the paper's design).
format: vibrotex-protocol/1

study:
  name: demo
  version: "1.0"
  description: Short demonstration of the vibrotex session loop (two textures, short stimuli).

display:
  url: "loop://"                 # in-process emulator
  refresh_hz: 3000.0             # paper: 3.0 kHz
  contactor_diameter_mm: 11.6    # paper: 11.6 mm
  velocity_mm_s: 50.0            # paper: 50 mm/s
  velocity_range_mm_s: null
  # The demo runs on the emulator, a process on a shared computer: its refresh deadlines and
  # its latency depend on the host's load, not on a device, so the demo tolerates any number
  # of missed deadlines and a p99 latency up to 1 s (the preflight still reports both). A study
  # on a display keeps the defaults, 0.01 and 40 ms (what people notice).
  max_missed_fraction: 1.0
  max_latency_ms: 1000

textures:
  - id: wood
    synthetic: wood
    seed: 1
  - id: sandpaper
    synthetic: sandpaper
    seed: 2

codec:
  quantizer: paper
  entropy: huffman
  skin_limit_hz: 1000.0
  curve: fingertip-default

# The levels span the paper's pattern where the calibrated observer decides them clearly
# (python -m experiment.session.calibration; the demo prints each level's predicted p):
# wood L = 14 not significant, L = 12 significant; sandpaper significant only at L = 6
# (16.2 %); truncation of wood not felt at b0 = 0 dB, felt at +6 dB. The knife-edge levels
# of the paper (wood b0 = 2 and 4 dB, sandpaper L = 8) are left to the okamoto2013 protocols.
conditions:
  linear:
    levels: [16, 14, 12, 10, 6]  # 25.0 %, 23.8 % (the paper's accepted level), 22.4 %, 20.8 %, 16.2 %
  threshold:
    shift_db: [-10, 0, 6]        # keep more than the curve, the curve itself, truncate more
    textures: [wood]

controls:
  per_texture: 4

design:
  repetitions: 3
  blocks: repetition
  break_s: 1
  no_repeat: true
  practice_trials: 1

presentation:
  mode: sequential
  stimulus_s: 0.2
  isi_s: 0.1
  iti_s: 0.1
  expected_response_s: 0.3

rating:
  points:
    - {value: 0, label: same, key: "1"}
    - {value: 1, label: probably same, key: "2"}
    - {value: 2, label: probably different, key: "3"}
    - {value: 3, label: different, key: "4"}

randomisation:
  seed: 1

analysis:
  alpha: 0.05
  correction: holm
  equivalence_margin: 0.5
