# Paper figure 6: Strehl vs magnitude for six band schemes, equal flux per band
#
# Paper figure 6: Strehl against magnitude for single 500, single 1700, summed,
# combined, weighted and mmse (equal flux per band, so two-band schemes get twice the
# photons of one band).
#   soapy_pwfs paper conf/paper/fig6_strehl_vs_magnitude_schemes.yaml [--profile quick|full]
name: fig6_strehl_vs_magnitude_schemes
kind: sweep
title: Strehl vs magnitude, band schemes
config: ../mkid_500_1700.yaml
set:
  wfs.oversampling: 4
x: {key: photometry.magnitude, label: guide star magnitude (V)}
# Single-band variants propagate only their band (same physics with R = inf, half the cost).
variants:
  single-500: {control.scheme: single, control.band: 0, wfs.wavelengths_nm: [500], wfs.bandwidths_nm: [50]}
  single-1700: {control.scheme: single, control.band: 0, wfs.wavelengths_nm: [1700], wfs.bandwidths_nm: [170]}
  summed: {control.scheme: summed}
  combined: {control.scheme: combined}
  weighted: {control.scheme: weighted}
  mmse: {control.scheme: mmse}
profiles:
  quick:
    # single-500 / single-1700 at these magnitudes are the 0.08" runs of the fig3 quick
    # profile (same configuration, seeds and frames); not repeated here.
    x: [8, 12, 14]
    variants: [combined, summed]
    seeds: 1
    frames: 300
    burn_in_frames: 100
  full:
    # single-500 / single-1700: figure 3's 0.08" runs (shared store); every run of
    # this profile is also figure 5's.
    x: [8, 12, 14, 10, 13, 15, 11, 12.5, 13.5, 14.5]  # coarse to fine: a campaign cut short still spans the range
    seeds: 4
    # 1000 frames after burn-in: the long exposure is then within 0.005 of a 3000-frame
    # one (benchmarks/long_exposure_convergence.py; docs/reproducing_the_paper.md), and
    # each run records its two halves' Strehl to show it.
    frames: 1200
    burn_in_frames: 200
