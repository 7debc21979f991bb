# Base of the Strehl-versus-sensing-bandwidth study (prism dispersion), small sizes
#
# Base configuration of the Strehl-versus-sensing-bandwidth study (docs/dispersion.md):
#   python -m soapy_pwfs.experiments.dispersion_bandwidth conf/dispersion_loop.yaml \
#       --out runs/dispersion_bandwidth
# The study replaces wfs.wavelengths_nm / bandwidths_nm (four sub-bands across each
# bandwidth), the detector and control.scheme per variant. Small on purpose (a shared
# 2-core machine): 24 px pupils, 120 phase px (the bluest sub-band centre of the widest,
# 60 % band, 465 nm, has r0 = 2.07 phase px: no sub-band is below the 2 px rule), 120 KL
# modes, 200 frames, one atmosphere.
name: dispersion_bandwidth
seed: 1
telescope: {diameter_m: 8.0, central_obstruction: 0.14}
atmosphere:
  r0_500nm_m: 0.15          # 0.67" seeing (an ELT-site median)
  L0_m: 25.0
  layers: [{fraction: 1.0, wind_speed_m_s: 10.0}]
wfs:
  wavelengths_nm: [600.0]
  bandwidths_nm: [60.0]
  detector_pupil_px: 24
  pupil_separation_px: 4
  oversampling: 5
  modulation_arcsec: 0.03   # 1.9 lambda/D at 600 nm (XAO-like small modulation)
detector: {type: ccd}   # the study's MKID variants quote R at the centre (600 nm)
photometry: {magnitude: 8.0, model: stellar}
dm: {n_modes: 120}
control: {scheme: summed, gain: 0.5}
loop: {frames: 200, burn_in_frames: 50}
numerics: {threads: 1}
output: {save_modal_telemetry: false, figures: false}
dispersion:
  enabled: true
  glasses: [CaF2, N-F2]        # the HARMONI-like design of conf/dispersion/designs.yaml
  design_wavelength_nm: 1200.0
  reference_wavelength_nm: 600.0
  pupil_centre_px: 137.5       # its 250 px XAO layout: offsets in px of that design
