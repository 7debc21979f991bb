# Five MKID bands over 500-1700 nm behind one pyramid, combined slopes, R = 30
#
# Five MKID energy bands spanning 500-1700 nm behind one pyramid (the paper's future work),
# slopes of all bands concatenated, R = 30 at 1 um (expected for large MKID arrays).
# Derived quantities: soapy_pwfs info conf/mkid_5band.yaml

name: mkid_5band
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
  wavelengths_nm: [500, 800, 1100, 1400, 1700]
  bandwidths_nm: [300, 300, 300, 300, 300]   # contiguous 350-1850 nm
  modulation_arcsec: 0.08   # 6.21 lambda/D at 500 nm, 1.83 at 1700 nm
  detector_pupil_px: 40     # "PWFS pupil sampling"
  pupil_separation_px: 4
  oversampling: 4           # 160 phase px: r0(500 nm) = 2.4 px (the sampling rule; 2 warns)
  normalisation: global
detector:
  type: mkid
  read_noise_e: 0.0
  resolving_power: 30.0     # at reference_wavelength_nm; R scales as 1/lambda
  reference_wavelength_nm: 1000.0
  dead_time_us: 0.0
  pixel_yield: 1.0
photometry:
  magnitude: 8.0
  model: stellar           # zero-colour star: photons per band from the zero points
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
