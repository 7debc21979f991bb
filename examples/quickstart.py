"""Quickstart: a pyramid WFS in a closed loop from Python, no YAML.

Builds a 1700 nm modulated pyramid read by a photon-counting (MKID-like) detector on a
4 m telescope, a 100-mode KL DM and a one-layer atmosphere, closes the loop for 100
frames and prints the H-band Strehl. Run: ``python examples/quickstart.py``.
"""

import numpy as np

from soapy_pwfs.control import Integrator, svd_control_matrix
from soapy_pwfs.detectors.mkid import MKIDDetector
from soapy_pwfs.families.pyramid import pyramid_sensor
from soapy_pwfs.optics import PolychromaticPyramid, circular_pupil, make_geometry
from soapy_pwfs.physics.atmosphere import Atmosphere, Layer
from soapy_pwfs.physics.dm import ModalDM, make_kl_modes
from soapy_pwfs.physics.science import ScienceCamera

D, obstruction, frame_time = 4.0, 0.14, 1e-3
geometry = make_geometry(detector_pupil_px=20, oversampling=2, pupil_separation_px=4)
pupil = circular_pupil(geometry.n_phase, obstruction)

pyramid = PolychromaticPyramid([1700.0], D, modulation_arcsec=0.2, geometry=geometry, pupil=pupil)
detector = MKIDDetector((geometry.detector_size_px,) * 2, [1700.0], frame_time, dead_time_us=0.0)
sensor = pyramid_sensor(pyramid, detector, photons_per_band=[1e6])  # one band: itself

dm = ModalDM(make_kl_modes(100, pupil, obstruction), pupil)
interaction = sensor.interaction_matrix(dm.opd_nm, dm.n_modes, amplitude_nm=10.0)
control = svd_control_matrix(interaction)  # no truncation: see docs/model_choices.md

rng = np.random.default_rng(1)
atmosphere = Atmosphere(
    geometry.n_phase,
    D / geometry.n_phase,
    r0_500nm_m=0.12,
    L0_m=25.0,
    layers=[Layer(1.0, 10.0, 0.0)],
    frame_time_s=frame_time,
    rng=rng,
    interpolation_order=1,  # bilinear, the fastest (YAML runs default to 3, cubic)
)
science = ScienceCamera(pupil, wavelength_nm=1650.0, burn_in_frames=30)
integrator = Integrator(dm.n_modes, gain=0.6, delay_frames=1)

commands = integrator.commands
for _ in range(100):
    residual = atmosphere.next_opd_nm() - dm.opd_nm(commands)
    science.record(residual)
    _, slopes = sensor.measure(residual, rng)
    commands = integrator.step(control.matrix @ slopes)

print(f"long-exposure Strehl at 1650 nm: {science.long_exposure_strehl:.3f}")
print(f"residual RMS over the last 10 frames: {np.mean(science.rms_history[-10:]):.1f} nm")
