# On-line optical gains, N-band study: 350-1850 nm as 1 MKID bin, 160 phase px
#
# Issue 13, N-band study: the same 350-1850 nm light cut into 1 contiguous MKID bin(s)
# of equal width (width = spacing = 1500 / 1 nm), centres at the bin midpoints. The
# optics propagate each band at its centre; the band width enters the photometry and,
# at finite resolving power, the band confusion (photons near a bin edge are
# misassigned; docs/model_choices.md). 160 phase px (5 cm): r0 at the bluest centre
# >= 2.4 px (soapy_pwfs info does not warn). Photometry "equal": every band gets the
# same flux; the study shifts the magnitude by 2.5 log10(N / 2) for equal total flux.
name: og_nband_1
seed: 1
telescope: {diameter_m: 8.0, central_obstruction: 0.14}
atmosphere:
  r0_500nm_m: 0.12
  L0_m: 25.0
  layers:
    - {fraction: 1.0, wind_speed_m_s: 10.0, wind_direction_deg: 0.0}
wfs:
  wavelengths_nm: [1100]
  bandwidths_nm: [1500]
  modulation_arcsec: 0.08
  detector_pupil_px: 40
  pupil_separation_px: 4
  oversampling: 4
detector: {type: mkid, resolving_power: .inf, reference_wavelength_nm: 1000.0}
photometry: {magnitude: 8.0, model: equal}
dm: {n_modes: 500}
control:
  scheme: combined
  gain: 0.6
  delay_frames: 1
science: {wavelength_nm: 1650}
loop: {frame_rate_hz: 1000, frames: 400, burn_in_frames: 150}
