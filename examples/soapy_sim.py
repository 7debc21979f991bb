"""Soapy closed loop whose WFS is soapy_pwfs's polychromatic MKID pyramid.

Soapy (0.15) runs the atmosphere, the KL DM, the MVM reconstructor and the science
camera; ``register()`` makes ``type: PolychromaticPyramid`` in a plain Soapy YAML resolve
to our sensor. Run::

    python examples/soapy_sim.py                 # conf/soapy/mkid_pwfs.yaml, 8 m, 500 modes
    python examples/soapy_sim.py --quick         # 2 m, 40 modes, 100 frames (seconds)
"""

import argparse
from pathlib import Path

import soapy

from soapy_pwfs import soapy_plugin

CONF = Path(__file__).resolve().parents[1] / "conf" / "soapy" / "mkid_pwfs.yaml"
QUICK = {
    "pupilSize": 32,
    "nIters": 100,
    "Telescope.telDiam": 2.0,
    "Telescope.obsDiam": 0.28,
    "WFS.0.nxSubaps": 16,
    "WFS.0.amplitude_modulation": 0.3,
    "DM.0.nxActuators": 40,
    "Science.0.pxls": 64,
}

parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
parser.add_argument("--quick", action="store_true", help="small telescope, seconds to run")
parser.add_argument("--frames", type=int, help="loop frames")
args = parser.parse_args()
overrides = dict(QUICK) if args.quick else {}
if args.frames:
    overrides["nIters"] = args.frames
overrides["verbosity"] = 0

soapy_plugin.register()  # before soapy.Sim: declares our keys, adds our classes
sim = soapy_plugin.load_sim(CONF, overrides)  # soapy.Sim(CONF) when there is nothing to change
sim.aoinit()
sim.makeIMat(forceNew=True)
sim.aoloop()

wfs = sim.wfss[0]
print(
    f"WFS: {type(wfs).__name__}, bands {wfs.pyramid.wavelengths_nm.tolist()} nm, "
    f"scheme {wfs.plan.scheme.name}, {wfs.n_measurements} slopes, "
    f"{wfs.photons_per_band.round()} photons/frame/band (soapy {soapy.__version__})"
)
frames = sim.config.sim.nIters
print(f"Long-exposure Strehl at 1650 nm after {frames} frames: {sim.longStrehl[0][-1]:.3f}")
