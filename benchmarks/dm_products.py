"""Per-frame cost of the two mirrors at 160 phase px, 500 modes (issue 23).

    python benchmarks/dm_products.py

Prints, for three interleaved rounds, the ms of one DM shape (``opd_nm``) and of a
shape plus its projection back on the modes, on one BLAS thread, for the dense KL
mirror (``dm.basis: kl``) and the actuator mirror (``dm.basis: actuator_kl``).
"""

import time

import numpy as np

from soapy_pwfs.optics.geometry import circular_pupil
from soapy_pwfs.physics.dm import ModalDM, make_kl_modes
from soapy_pwfs.physics.dm_actuators import (
    ActuatorDM,
    actuator_kl_basis,
    actuator_positions,
    default_actuators_across,
    influence_matrix,
)
from soapy_pwfs.runtime.threads import single_threaded_blas

N_PX, N_MODES, DIAMETER, OBSTRUCTION = 160, 500, 8.0, 0.14


def per_call_ms(call, repeats: int = 200) -> float:
    call()
    start = time.perf_counter()
    for _ in range(repeats):
        call()
    return (time.perf_counter() - start) / repeats * 1e3


def main() -> None:
    pupil = circular_pupil(N_PX, OBSTRUCTION)
    kl = ModalDM(make_kl_modes(N_MODES, pupil, OBSTRUCTION).astype(np.float32).astype(float), pupil)
    positions, pitch = actuator_positions(default_actuators_across(N_MODES), DIAMETER, OBSTRUCTION)
    influence = influence_matrix(pupil, DIAMETER, positions, pitch, 0.15)
    basis, _ = actuator_kl_basis(influence, positions, 25.0, N_MODES)
    mirrors = {"kl": kl, "actuator_kl": ActuatorDM(influence, basis, pupil)}
    commands = np.random.default_rng(0).normal(size=N_MODES)
    with single_threaded_blas():
        for _ in range(3):
            row = {
                name: (
                    round(per_call_ms(lambda dm=dm: dm.opd_nm(commands)), 3),
                    round(per_call_ms(lambda dm=dm: dm.project(dm.opd_nm(commands))), 3),
                )
                for name, dm in mirrors.items()
            }
            print("ms (shape, shape + projection):", row)


if __name__ == "__main__":
    main()
