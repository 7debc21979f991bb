"""Closed-loop check of the on-line modal gain optimiser before the loop reads
``control.modal_gains`` (issue 19): optimised gains against fixed scalar gains, paired.

    python benchmarks/modal_gains_closed_loop.py --magnitudes 8 12 14 --seeds 1 2

For this process only, the loop's ``Integrator`` is replaced by one that feeds a
:class:`~soapy_pwfs.control.modal_gains.ModalGainOptimizer` (``observe`` with the frame's
estimate and the command applied at that frame, before the step) and applies its gains
through ``modal_gain``: the loop itself is untouched. Prints one JSON line per run. Once
the loop wires ``control.modal_gains: optimized``, run the same comparison with
``--set control.modal_gains=optimized`` and retire this script.
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np

import soapy_pwfs.loop as loop_module
from soapy_pwfs.config import load_config
from soapy_pwfs.control.integrator import Integrator
from soapy_pwfs.control.modal_gains import ModalGainOptimizer
from soapy_pwfs.loop import Simulation


class OptimisedIntegrator(Integrator):
    """The loop's integrator with its per-mode gains set by the optimiser."""

    settings: dict = {}  # noqa: RUF012 (set per run, read by the loop's construction)
    last: OptimisedIntegrator | None = None

    def __init__(self, n_modes, gain, delay_frames=1, leak=0.0):
        super().__init__(n_modes, gain, delay_frames, leak)
        self.optimizer = ModalGainOptimizer(
            n_modes, delay_frames, leak, bootstrap_gain=gain, **self.settings
        )
        self.frame = 0
        OptimisedIntegrator.last = self

    def step(self, measurement):
        gains = self.optimizer.observe(self.frame, measurement, self.commands)
        if gains is not None:
            self.modal_gain = gains / self.gain
        self.frame += 1
        return super().step(measurement)


def run(config_path: str, magnitude: float, seed: int, gain: float, optimise: bool, frames: int):
    """Long-exposure Strehl of one run (and the optimiser's updates when it ran)."""
    config = load_config(
        config_path, {"photometry.magnitude": magnitude, "seed": seed, "control.gain": gain}
    )
    loop_module.Integrator = OptimisedIntegrator if optimise else Integrator
    OptimisedIntegrator.settings = {
        "bootstrap_frames": config.control.gain_bootstrap_frames,
        "update_frames": config.control.gain_update_frames,
        "modulus_margin": config.control.gain_modulus_margin,
        "mode_pooling": config.control.gain_mode_pooling,
    }
    result = Simulation(config).run(frames=frames, modal_telemetry=False)
    out = {
        "magnitude": magnitude,
        "seed": seed,
        "gains": "optimized" if optimise else gain,
        "long_exposure_strehl": result.long_exposure_strehl,
    }
    if optimise:
        out["updates"] = [
            (frame, np.percentile(g, [5, 50, 95]).round(3).tolist())
            for frame, g in OptimisedIntegrator.last.optimizer.updates
        ]
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--config", default="conf/pwfs_1700.yaml")
    parser.add_argument("--magnitudes", type=float, nargs="+", default=[8.0, 12.0, 14.0])
    parser.add_argument("--seeds", type=int, nargs="+", default=[1, 2])
    parser.add_argument("--gains", type=float, nargs="+", default=[0.2, 0.4, 0.6, 0.8])
    parser.add_argument("--bootstrap-gain", type=float, default=0.6)
    parser.add_argument("--frames", type=int, default=600)
    args = parser.parse_args()
    for magnitude in args.magnitudes:
        for seed in args.seeds:
            runs = [(g, False) for g in args.gains] + [(args.bootstrap_gain, True)]
            for gain, optimise in runs:
                start = time.perf_counter()
                out = run(args.config, magnitude, seed, gain, optimise, args.frames)
                out["seconds"] = round(time.perf_counter() - start, 1)
                print(json.dumps(out), flush=True)


if __name__ == "__main__":
    main()
