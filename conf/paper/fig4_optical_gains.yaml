# Paper figure 4: optical gains of KL modes 16 and 305 at 500 and 1700 nm, magnitude 10
#
# Paper figure 4: true vs measured amplitude of KL modes 16 and 305 at 500 and 1700 nm,
# magnitude 10, with each band's own reconstruction; gains by the paper's closed-loop fit
# and by the feedback-free push-pull method around residuals of the same loop.
#   soapy_pwfs paper conf/paper/fig4_optical_gains.yaml [--profile quick|full]
name: fig4_optical_gains
kind: gains
title: Optical gains of KL modes 16 and 305, magnitude 10
config: ../mkid_500_1700.yaml
modes: [16, 305]
set:
  wfs.oversampling: 4
  photometry.magnitude: 10
  control.scheme: combined
profiles:
  quick: {frames: 500, burn_in_frames: 200}
  full: {frames: 3000, burn_in_frames: 500}
