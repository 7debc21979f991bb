# Photon-stream loop at 1700 nm: fixed-count frames of the last 10000 photons
#
# Photon-stream loop on the paper's 1700 nm sensor: fixed-count frames (the paper's
# "fixed signal-to-noise frame from the last 10000 photons, updated every 100").
# Everything not set here is conf/pwfs_1700.yaml's value (the schema defaults match it).
# See docs/photon_stream.md. Derived quantities: soapy_pwfs info conf/stream_fixed_count.yaml
name: stream_fixed_count
seed: 1
atmosphere:
  r0_500nm_m: 0.12
  layers:
    - {fraction: 1.0, wind_speed_m_s: 10.0, wind_direction_deg: 0.0}
wfs:
  wavelengths_nm: [1700]
  modulation_arcsec: 0.08   # 12 points at 1700 nm
photometry:
  magnitude: 14.0           # ~1100 photons per 1 ms modulation cycle
control:
  scheme: single
  # Gain per frame. Frames overlap: a 10000-photon window (~9 ms here) is updated every
  # sub-step (0.25 ms), so one error is integrated ~36 times; 0.6 diverges (Strehl 0),
  # 0.05 gives 0.71 (300 cycles, measured). Scale the gain by update / window.
  gain: 0.05
loop:
  frame_rate_hz: 1000       # the modulation cycle: 1 ms
  frames: 1000              # cycles simulated (1 s)
  burn_in_frames: 250
frame_builder:
  type: fixed_count
  n_substeps: 4             # 3 modulation points per 250 us sub-step
  sample_period_us: 1.0     # MKID read-out: 1 MHz
  turbulence_update: substep
  latency_us: 0.0
  fixed_count:
    photons_per_frame: 10000
    update_every_photons: 100
