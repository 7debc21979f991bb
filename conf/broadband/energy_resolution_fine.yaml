# Energy resolution against 2, 3 and 8 MKID bins over 450-1800 nm (a study definition)
# soapy_pwfs energy-resolution broadband/energy_resolution_fine --out runs/energy_fine
# (docs/broadband.md section 10). The same study as energy_resolution.yaml on a finer
# grid: 24 channels of 56.25 nm (12.5 % of 450 nm), which 2, 3 and 8 equal bins divide.
# Its two-bin row against energy_resolution.yaml's is the distance from converged in
# the number of channels.
base: ../mkid_broadband.yaml
set:
  wfs.wavelengths_nm: [534.375, 703.125, 871.875, 1040.625, 1209.375, 1378.125, 1546.875, 1715.625]
  wfs.bandwidths_nm: [168.75]
  wfs.spectral_samples: [3]
  control.modal_gains: optimized
reference:
  detector.type: ccd
  detector.resolving_power: .inf
  control.scheme: summed
layouts:
  bins8: {}                                # 450-618.75-787.5-...-1800 nm
  bins3:                                   # 450-900-1350-1800 nm
    wfs.wavelengths_nm: [675.0, 1125.0, 1575.0]
    wfs.bandwidths_nm: [450]
    wfs.spectral_samples: [8]
  bins2:                                   # 450-1125-1800 nm
    wfs.wavelengths_nm: [787.5, 1462.5]
    wfs.bandwidths_nm: [675]
    wfs.spectral_samples: [12]
resolving_powers: [5, 10, 20, 30, 50, .inf]
schemes: [combined, weighted]
