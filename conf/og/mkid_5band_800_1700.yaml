# On-line optical gains, N-band study: 5 MKID bands in 800-1700 nm, 80 phase px
#
# Issue 13, N-band study: 5 MKID bands in 800-1700 nm where 80 phase px
# (10 cm) sample r0 validly: r0(800 nm) = 0.21 m = 2.1 px, r0(1700 nm) = 0.52 m = 5.2 px
# (soapy_pwfs info does not warn). Equal flux per band, as the paper.
name: og_5band_800_1700
seed: 1
telescope: {diameter_m: 8.0, central_obstruction: 0.14}
atmosphere:
  r0_500nm_m: 0.12
  L0_m: 25.0
  layers:
    - {fraction: 1.0, wind_speed_m_s: 10.0, wind_direction_deg: 0.0}
wfs:
  wavelengths_nm: [800, 1025, 1250, 1475, 1700]
  bandwidths_nm: null        # 10 % of centre (photometry only; equal model ignores it)
  modulation_arcsec: 0.08
  detector_pupil_px: 40
  pupil_separation_px: 4
  oversampling: 2
detector: {type: mkid, resolving_power: .inf}
photometry: {magnitude: 8.0, model: equal}
dm: {n_modes: 500}
control:
  scheme: combined
  gain: 0.6
  delay_frames: 1
  optical_gain_compensation: estimate
  optical_gain_time_constant_frames: 100
science: {wavelength_nm: 1650}
loop: {frame_rate_hz: 1000, frames: 400, burn_in_frames: 150}
