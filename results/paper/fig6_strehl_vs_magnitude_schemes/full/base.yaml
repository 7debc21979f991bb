name: mkid_500_1700
seed: 1
telescope:
  diameter_m: 8.0
  central_obstruction: 0.14
atmosphere:
  r0_500nm_m: 0.12
  L0_m: 25.0
  layers:
  - fraction: 1.0
    wind_speed_m_s: 10.0
    wind_direction_deg: 0.0
wfs:
  wavelengths_nm:
  - 500
  - 1700
  bandwidths_nm:
  - 50
  - 170
  modulation_arcsec: 0.08
  detector_pupil_px: 40
  pupil_separation_px: 4
  oversampling: 4
  normalisation: global
detector:
  type: mkid
  read_noise_e: 0.0
  resolving_power: .inf
  dead_time_us: 0.0
  pixel_yield: 1.0
photometry:
  magnitude: 8.0
  model: equal
dm:
  n_modes: 500
control:
  scheme: combined
  band: 0
  gain: 0.6
  delay_frames: 1
  svd_truncate_count: 0
  pushpull_nm: 10.0
science:
  wavelength_nm: 1650
loop:
  frame_rate_hz: 1000
  frames: 1000
  burn_in_frames: 200
