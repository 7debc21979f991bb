# A broadband MKID pyramid: 450-1800 nm in five contiguous energy bins of 270 nm, each
# bin sensed as a broadband source (wavelength samples inside it, docs/broadband.md),
# slopes of all bins concatenated. The reference it must beat is the same optics read by
# a CCD: one polychromatic image of the whole spectrum (--set detector.type=ccd
# --set detector.resolving_power=.inf --set control.scheme=summed).
# Derived quantities (and the band-confusion matrix): soapy_pwfs info conf/mkid_broadband.yaml

name: mkid_broadband
seed: 1
telescope:
  diameter_m: 8.0
  central_obstruction: 0.14
atmosphere:
  r0_500nm_m: 0.12
  L0_m: 25.0
  layers:
    - {fraction: 1.0, wind_speed_m_s: 10.0, wind_direction_deg: 0.0}
wfs:
  wavelengths_nm: [585, 855, 1125, 1395, 1665]
  bandwidths_nm: [270]      # contiguous bins: 450-720-990-1260-1530-1800 nm
  spectral_samples: [3, 2, 2, 2, 1]   # docs/broadband.md's rule: sub-intervals <= 20 % of the blue edge
  modulation_arcsec: 0.08   # 6.9 lambda/D at 450 nm, 1.7 at 1800 nm
  detector_pupil_px: 40
  pupil_separation_px: 4
  oversampling: 4           # 160 phase px: r0(450 nm) = 2.1 px (the sampling rule needs 2)
  normalisation: global
detector:
  type: mkid
  resolving_power: 30.0     # at reference_wavelength_nm; R = 30 x 1000 nm / lambda
  reference_wavelength_nm: 1000.0
  resolution_scaling: constant_energy_width
  dead_time_us: 0.0
  pixel_yield: 1.0
photometry:
  magnitude: 8.0
  model: stellar            # a zero-colour star: photons per nm fall ~10x from 450 to 1800 nm
dm:
  n_modes: 500
control:
  scheme: combined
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
