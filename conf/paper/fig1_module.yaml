# Paper figure 1: the PWFS module at 500 and 1700 nm (residual phase, PSF, frames)
#
# Paper figure 1: the PWFS module at 500 and 1700 nm, 0.08" modulation -- the residual
# phase after 10 closed-loop frames, the modulated PSF at the pyramid tip and the
# noiseless detector frames.
#   soapy_pwfs paper conf/paper/fig1_module.yaml [--profile quick|full]
name: fig1_module
kind: module
title: PWFS module at 500 and 1700 nm, 0.08 arcsec, 10 closed-loop frames
config: ../mkid_500_1700.yaml
frames_closed: 10
set:
  wfs.oversampling: 4          # 160 phase px: r0(500 nm) = 2.4 px (the sampling rule)
  photometry.magnitude: 8
profiles:
  quick: {}
  full: {}
