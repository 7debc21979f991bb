# Paper figure 5: Strehl vs photons per frame for six band schemes (figure 6's runs)
#
# Paper figure 5: Strehl against photons per frame (the sensor's total over its bands),
# single 500, single 1700, summed ("CCD with no dispersion"), combined, weighted and mmse.
# Its runs are figure 6's (a sweep over magnitude, equal flux per band, so a two-band
# scheme detects twice the photons of one band at the same magnitude), plotted against
# the total photons per frame: the paper's "same number of photons per frame"
# comparison is a reading of the curves at one abscissa. Running figure 5 or 6 first
# makes the other free (shared store, runs/paper/store).
#   soapy_pwfs paper conf/paper/fig5_strehl_vs_photons.yaml [--profile quick|full]
name: fig5_strehl_vs_photons
kind: sweep
title: Strehl vs photons per frame (total over the sensing bands)
config: ../mkid_500_1700.yaml
set:
  wfs.oversampling: 4
x: {key: photometry.magnitude, plot: photons_total, label: photons per frame at the WFS (all bands), log: true}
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
    # figure 3's and figure 6's quick runs: nothing new to run after those two.
    x: [8, 12, 14]
    variants: [single-500, single-1700, combined]
    seeds: 1
    frames: 300
    burn_in_frames: 100
  full:
    x: [8, 12, 14, 10, 13, 15, 11, 12.5, 13.5, 14.5]  # coarse to fine: a campaign cut short still spans the range
    seeds: 4
    # 1000 frames after burn-in: the long exposure is then within 0.005 of a 3000-frame
    # one (benchmarks/long_exposure_convergence.py; docs/reproducing_the_paper.md), and
    # each run records its two halves' Strehl to show it.
    frames: 1200
    burn_in_frames: 200
