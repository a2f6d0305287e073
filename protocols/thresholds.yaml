# Detection thresholds of the seed paper's display (Okamoto & Yamada, IEEE ToH 6(1), 2013):
# a voice-coil vibrator with a round 11.6 mm contactor. Sinusoid bursts at eight frequencies,
# two-interval forced choice, QUEST+ (Watson 2017). The fitted curve replaces the codec's
# assumed one:
#   vibrotex run protocols/thresholds.yaml --participant P01
#   vibrotex thresholds vibrotex-data -o my-curve.csv
#   vibrotex compress synthetic:wood -o wood.vtc --shift 0 --curve my-curve.csv
# "paper:" marks what the paper states; "our choice:" what it does not state and vibrotex chose.
format: vibrotex-protocol/1
task: threshold

study:
  name: thresholds-seed
  version: "1.0"
  description: >
    Vibrotactile detection thresholds at the fingertip on the seed paper's display, for the
    threshold-truncation method (its curve shifted by b0 dB).

display:
  url: "loop://"                 # our choice: in-process emulator; set /dev/ttyACM0 for the device
  contactor_diameter_mm: 11.6    # paper: round contactor, 11.6 mm (1.06 cm^2)
  max_amplitude_um: 50.0         # our choice: the largest peak displacement commanded
  max_missed_fraction: 0.01      # preflight: at most 1 % of refreshes may miss their deadline
  max_latency_ms: 40             # preflight: p99 hand-to-output latency under 40 ms
  calibration:                   # our choice: none measured yet; measure the display's response
    source: "none: a flat response is assumed (no calibration measured)"
    gain_db: []                  # e.g. [{frequency_hz: 20, gain_db: -1.5}, ...]

stimulus:
  frequencies_hz: [20, 40, 80, 160, 250, 320, 500, 1000]   # our choice: 20 Hz to the codec's 1 kHz band edge
  duration_s: 0.5                # our choice
  ramp_s: 0.05                   # our choice: raised-cosine on and off

procedure:
  paradigm: 2ifc                 # our choice: two intervals, keys 1 and 2 (guess rate 0.5)
  method: questplus              # our choice: QUEST+ (Watson 2017)
  trials_per_frequency: 40       # our choice; see the benchmark (docs) for the accuracy it buys
  interleave: random             # our choice: frequencies interleaved at random
  practice_trials: 2             # our choice
  psychometric: {family: weibull, lapse: 0.02}        # our choice
  prior:
    curve: fingertip-default     # our choice: the shipped curve (anchored at 0.1 um, 250 Hz)...
    shift_db: 4                  # ... +4 dB: 1.06 cm^2 against 2.9 cm^2, -3 dB per doubling
    sd_db: 10                    # our choice: a broad prior (Verrillo 1963 summation; assumption)

presentation:
  isi_s: 0.5                     # our choice
  iti_s: 0.8                     # our choice

design:
  break_every: 100               # our choice: a break every 100 trials
  break_s: 60                    # our choice

randomisation:
  seed: 2013                     # our choice: the order of frequencies and target intervals
