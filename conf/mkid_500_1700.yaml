# The paper's default: MKID pyramid sensing 500 + 1700 nm at once, combined slopes
#
# The paper's default: an MKID-read pyramid sensing 500 and 1700 nm at once,
# slopes of both bands concatenated ("combined wavelength").
# Derived quantities: soapy_pwfs info conf/mkid_500_1700.yaml

name: mkid_500_1700
seed: 1
telescope:
  diameter_m: 8.0
  central_obstruction: 0.14
atmosphere:
  r0_500nm_m: 0.12          # r0(1700 nm) = 0.521 m by the 6/5 law (the paper's table says 0.33)
  L0_m: 25.0
  layers:
    - {fraction: 1.0, wind_speed_m_s: 10.0, wind_direction_deg: 0.0}
wfs:
  wavelengths_nm: [500, 1700]
  bandwidths_nm: [50, 170]   # photometry only (the paper: equal flux per band)
  modulation_arcsec: 0.08   # 6.21 lambda/D at 500 nm, 1.83 at 1700 nm
  detector_pupil_px: 40     # "PWFS pupil sampling"
  pupil_separation_px: 4
  oversampling: 4           # 160 phase px: r0(500 nm) = 2.4 px (the sampling rule; 2 warns)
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
  svd_truncate_count: 0     # the paper zeroed 42; see docs/model_choices.md
  pushpull_nm: 10.0
science:
  wavelength_nm: 1650
loop:
  frame_rate_hz: 1000
  frames: 1000
  burn_in_frames: 200
