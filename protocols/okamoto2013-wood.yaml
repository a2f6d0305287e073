# Okamoto & Yamada, "Lossy Data Compression of Vibrotactile Material-Like Textures",
# IEEE Transactions on Haptics 6(1):69-80, 2013 -- the wood study.
# "paper:" marks what the paper states; "our choice:" marks what it does not state and
# vibrotex chose. Check it with:  vibrotex protocol validate protocols/okamoto2013-wood.yaml
format: vibrotex-protocol/1

study:
  name: okamoto2013-wood
  version: "1.0"
  description: >
    Dissimilarity of uncompressed and compressed wood textures: linear and log
    quantization of the DCT amplitude spectrum with L levels, and truncation of the
    components below a detection-threshold curve shifted by b0 dB.

display:
  url: "loop://"                 # our choice: in-process emulator; set /dev/ttyACM0 for the device
  refresh_hz: 3000.0             # paper: 3.0 kHz output refresh
  contactor_diameter_mm: 11.6    # paper: round contactor, 11.6 mm
  velocity_mm_s: 50.0            # paper: spectra computed for 50 mm/s
  velocity_range_mm_s: null      # paper: constant speed assumed (velocity dependence left open)
  max_missed_fraction: 0.01      # preflight: at most 1 % of refreshes may miss their deadline
  max_latency_ms: 40             # preflight: p99 hand-to-output latency under 40 ms

textures:
  - id: wood
    synthetic: wood              # our choice: synthetic stand-in for the measured profile
    seed: 1                      # (paper: 10 mm measured at ~0.5 um, NH-3SP profilometer)

codec:
  quantizer: paper               # paper: linear steps between max and min of C_k
  entropy: huffman               # paper: Huffman coding after the lossy step
  skin_limit_hz: null            # paper comparison: keep every component
  curve: fingertip-default       # our choice: default curve; its absolute anchor is an assumption
  log_range_db: 60               # our choice (the paper gives none): log levels span 60 dB below
                                 # each sign's largest |C_k|; smaller amplitudes are sent as zero

conditions:
  linear:
    levels: [4, 6, 8, 10, 12, 14]      # paper: sizes 12.5 % .. 23.8 % = log2(L)/16
  log:
    levels: [4, 6, 8, 10, 12, 14]      # paper: log-PCM style, same L as linear
  threshold:
    shift_db: [0, 2, 4, 6, 8, 10]      # paper: shifted curve; wood differed at 4 dB. our choice: the grid

controls:
  per_texture: 8                 # our choice: uncompressed-uncompressed pairs per session

design:
  repetitions: 4                 # our choice: presentations of each compressed condition
  blocks: repetition             # our choice: one block per repetition
  break_s: 60                    # our choice
  no_repeat: true                # our choice: never the same condition twice in a row
  practice_trials: 4             # our choice

presentation:
  mode: sequential               # our choice: A then B with fixed durations
  stimulus_s: 3.0                # our choice
  isi_s: 1.0                     # our choice
  iti_s: 1.0                     # our choice
  expected_response_s: 2.0       # our choice: used for the duration estimate only

rating:                          # paper: four points, same 0 .. different 3
  prompt: "How different were the two textures?"
  points:
    - {value: 0, label: same, key: "1"}
    - {value: 1, label: probably same, key: "2"}
    - {value: 2, label: probably different, key: "3"}
    - {value: 3, label: different, key: "4"}

randomisation:
  seed: 2013                     # our choice: study seed; schedule = f(seed, participant id)

analysis:
  alpha: 0.05                    # paper: pairwise t-tests against the uncompressed pairs
  correction: holm               # our choice
  equivalence_margin: 0.5        # our choice: TOST margin in rating points
