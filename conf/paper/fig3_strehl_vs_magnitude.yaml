# Paper figure 3: Strehl vs magnitude, single 500 / 1700 nm, 0.08 and 0.16 arcsec
#
# Paper figure 3: Strehl against magnitude for PWFS_500 and PWFS_1700 alone, at 0.08"
# and 0.16" modulation; mean and spread over 4 atmospheres in the full profile.
#   soapy_pwfs paper conf/paper/fig3_strehl_vs_magnitude.yaml --profile quick   # minutes
#   soapy_pwfs paper conf/paper/fig3_strehl_vs_magnitude.yaml --profile full    # hours
name: fig3_strehl_vs_magnitude
kind: sweep
title: Strehl vs magnitude, single 500 / 1700 nm, 0.08 and 0.16 arcsec
config: ../mkid_500_1700.yaml
set:
  wfs.oversampling: 4          # every sensing band r0 >= 2 phase px (docs/model_choices.md)
x: {key: photometry.magnitude, label: guide star magnitude (V)}
# Single-band variants propagate only their band (same physics with R = inf, half the cost).
variants:
  500nm 0.08as: {control.scheme: single, control.band: 0, wfs.wavelengths_nm: [500], wfs.bandwidths_nm: [50], wfs.modulation_arcsec: 0.08}
  1700nm 0.08as: {control.scheme: single, control.band: 0, wfs.wavelengths_nm: [1700], wfs.bandwidths_nm: [170], wfs.modulation_arcsec: 0.08}
  500nm 0.16as: {control.scheme: single, control.band: 0, wfs.wavelengths_nm: [500], wfs.bandwidths_nm: [50], wfs.modulation_arcsec: 0.16}
  1700nm 0.16as: {control.scheme: single, control.band: 0, wfs.wavelengths_nm: [1700], wfs.bandwidths_nm: [170], wfs.modulation_arcsec: 0.16}
profiles:
  quick:
    x: [8, 12, 14]
    seeds: 1
    frames: 300
    burn_in_frames: 100
  full:
    # The magnitudes of figures 5 and 6: their single-band runs are these 0.08" runs
    # (same fingerprint), taken from the shared store instead of run again.
    x: [8, 12, 14, 10, 13, 15, 11, 12.5, 13.5, 14.5]  # coarse to fine: a campaign cut short still spans the range
    seeds: 4
    # 1000 frames after burn-in: the long exposure is then within 0.005 of a 3000-frame
    # one (benchmarks/long_exposure_convergence.py; docs/reproducing_the_paper.md), and
    # each run records its two halves' Strehl to show it.
    frames: 1200
    burn_in_frames: 200
