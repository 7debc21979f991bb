# A 39 m MKID pyramid (HARMONI sampling, 250 px pupils), 500 + 1700 nm, actuator mirror
#
# Issue 23: an ELT-class MKID pyramid whose closed loop runs on a 2-core machine.
# 39 m, 28 % obstruction; the paper's two bands; 250 detector px per pupil (the paper's
# HARMONI sampling) and 500 phase px (oversampling 2: 7.8 cm), which samples
# r0(500 nm) = 0.157 m (a good Armazones night, seeing 0.65") with 2.0 px, the rule's
# floor. Modulation 0.02" = 7.6 lambda/D at 500 nm and 2.2 at 1700 nm (48 + 16 points).
# The mirror: 76 actuators across (M4-like pitch, 0.52 m), sparse influence functions,
# driven through the KL basis of its own space (dm.basis: actuator_kl): no
# modes x pixels array. 500 modes (calibration is 2 x 500 noiseless frames, ~10 min here);
# the fitting error of 500 modes on 39 m dominates the residual (soapy_pwfs info).
# Derived quantities: soapy_pwfs info conf/elt_xao_mkid.yaml; cost: soapy_pwfs bench --case elt

name: elt_xao_mkid
seed: 1
telescope:
  diameter_m: 39.0
  central_obstruction: 0.28
atmosphere:
  r0_500nm_m: 0.157
  L0_m: 25.0
  layers:
    - {fraction: 1.0, wind_speed_m_s: 10.0, wind_direction_deg: 0.0}
wfs:
  wavelengths_nm: [500, 1700]
  bandwidths_nm: [50, 170]
  modulation_arcsec: 0.02
  detector_pupil_px: 250
  pupil_separation_px: 10
  oversampling: 2
  normalisation: global
detector:
  type: mkid
  resolving_power: .inf
photometry:
  magnitude: 8.0
  model: equal
dm:
  n_modes: 500
  basis: actuator_kl
  actuators_across: 76
  coupling: 0.15
control:
  scheme: combined
  gain: 0.5
  delay_frames: 1
  pushpull_nm: 10.0
science:
  wavelength_nm: 1650
loop:
  frame_rate_hz: 1000
  frames: 100
  burn_in_frames: 30
output:
  save_modal_telemetry: false
