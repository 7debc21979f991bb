# What energy resolution buys a broadband MKID pyramid over a CCD (a study definition)
# soapy_pwfs energy-resolution broadband/energy_resolution --out runs/energy_resolution
# (docs/broadband.md section 10). Every variant reads the same ten 135 nm wavelength
# channels over 450-1800 nm (so one optics pass calibrates them all): the reference CCD
# sums them into one image; an MKID sorts the photons it measures into 2 or 5 energy bins.
base: ../mkid_broadband.yaml
set:
  wfs.spectral_samples: [2, 2, 2, 2, 2]   # ten channels of 135 nm (30 % of 450 nm at the blue end)
  control.modal_gains: optimized
reference:                                 # one spectrum-weighted image of 450-1800 nm
  detector.type: ccd
  detector.resolving_power: .inf
  control.scheme: summed
layouts:
  bins5: {}                                # 450-720-990-1260-1530-1800 nm
  bins2:                                   # 450-1125-1800 nm
    wfs.wavelengths_nm: [787.5, 1462.5]
    wfs.bandwidths_nm: [675]
    wfs.spectral_samples: [5, 5]
resolving_powers: [5, 10, 20, 30, 50, .inf]
schemes: [combined, weighted]
extra:
  # the paper's model: each bin's light sensed at its centre wavelength only
  bins2_monochromatic:
    wfs.wavelengths_nm: [787.5, 1462.5]
    wfs.bandwidths_nm: [675]
    wfs.spectral_samples: [1, 1]
    detector.resolving_power: .inf
    control.scheme: combined
loops:
  # the CCD, naive and noise-weighted concatenation, the worst R, the two-bin layout and
  # the paper's monochromatic model of it; magnitudes where photon noise decides
  variants: [ccd, bins5_Rinf_combined, bins5_Rinf_weighted, bins5_R5_weighted, bins2_Rinf_combined, bins2_monochromatic]
  magnitudes: [16, 17, 18]
  seeds: 1
  frames: 600
