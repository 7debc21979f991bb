# Chromatic pupil offset vs wavelength of HARMONI- and LBT-like prism designs
#
# soapy_pwfs dispersion conf/dispersion/designs.yaml --out runs/dispersion
#
# Chromatic pupil offset of pyramid designs, as in the paper's "Optical dispersion"
# figure (HARMONI-like at 250 px, LBT-like at 30 px; central wavelengths 450/600/800 nm;
# +-0.1 px limit). These are REPRESENTATIVE thin-prism designs built from glass data,
# not the paper's Zemax models (docs/dispersion.md explains the model and its limits).
centre_wavelengths_nm: [450, 600, 800]
wavelength_min_nm: 400
wavelength_max_nm: 2200
wavelength_step_nm: 2
limit_px: 0.1
designs:
  - name: HARMONI-like
    glasses: [CaF2, N-F2]          # fluorite crown + flint double pyramid
    design_wavelength_nm: 1200     # achromatic in the near infrared
    pupil_px: 250                  # XAO-scale sampling, as in the paper
    pupil_gap_px: 25
    pixel_pitch_um: 24
    relay_focal_length_mm: 100
    note: "representative ELT XAO double pyramid (not the HARMONI Zemax design)"
  - name: LBT-like
    glasses: [N-BK7, N-SF2]        # classic crown/flint double pyramid (Tozzi et al. 2008 concept)
    design_wavelength_nm: 750      # middle of a 600-1000 nm WFS band
    pupil_px: 30
    pupil_gap_px: 6
    pixel_pitch_um: 24
    relay_focal_length_mm: 100
    note: "representative 8 m double pyramid at 30 px (not the LBT Zemax design)"
  - name: single N-BK7 30px
    glasses: [N-BK7]               # uncorrected single pyramid, for reference
    design_wavelength_nm: 750
    pupil_px: 30
    pupil_gap_px: 6
    pixel_pitch_um: 24
    relay_focal_length_mm: 100
    note: "uncorrected single-glass pyramid at the LBT-like sampling"
# Energy bins of an MKID behind each design: the smallest R that keeps 95 % of every
# bin's photons within limit_px of the bin's registration (docs/broadband.md, section 9)
bins:
  lower_nm: 450
  upper_nm: 1800
  bin_counts: [2, 3, 5, 8, 12]
  resolving_powers: [5, 10, 20, 30, 50, .inf]   # columns of the table, R at the reference
  reference_wavelength_nm: 1000
  resolution_scaling: constant_energy_width    # R = R0 * 1000 nm / lambda
  coverage: 0.95
  spectrum: stellar
