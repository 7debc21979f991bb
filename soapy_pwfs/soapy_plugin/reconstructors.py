"""soapy_pwfs's reconstructors as Soapy reconstructor classes.

Every registered reconstructor member (``control.reconstructor``) becomes a Soapy
``Reconstructor`` type (``Reconstructor: type: PwfsSvd``, ``PwfsMmse``, or a
third-party member's name): Soapy measures the interaction matrix as usual, the member
makes the control matrix from it. The slope noise it weighs by comes from the plug-in's
sensors (ones for Soapy's own WFSs); a member that asks for the modes' open-loop
variance is refused, since Soapy's actuators have none.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from soapy import reconstruction

from soapy_pwfs.assembly.plan import config_from_dict
from soapy_pwfs.config.registry import RECONSTRUCTORS
from soapy_pwfs.soapy_plugin.keys import SoapyPluginError
from soapy_pwfs.soapy_plugin.wfs import MemberWFS


class MemberReconstructor(reconstruction.MVM):
    """A Soapy MVM reconstructor whose control matrix a soapy_pwfs member makes."""

    #: The reconstructor member it runs (set on each class :func:`reconstructor_classes`
    #: makes).
    member_name = "svd"

    def slope_noise_variance(self) -> np.ndarray:
        """Noise variance of every Soapy measurement, WFS after WFS: the plug-in's
        sensors' own (of the slopes Soapy receives, row weights applied), 1 elsewhere."""
        parts = []
        for wfs in self.wfss.values() if isinstance(self.wfss, dict) else self.wfss:
            if not isinstance(wfs, MemberWFS):  # one of Soapy's own WFSs
                parts.append(np.ones(int(wfs.n_measurements)))
                continue
            variance = np.asarray(wfs.sensor.slope_noise_variance(), dtype=float)
            weights = wfs.row_weights
            parts.append(variance if weights is None else variance * weights**2)
        return np.concatenate(parts)

    def _mode_variance(self) -> np.ndarray:
        raise SoapyPluginError(
            "Reconstructor.type",
            f"{type(self).__name__} needs the modes' open-loop variance, which Soapy's "
            "actuators do not have: use PwfsSvd, PwfsWeighted or Soapy's MVM",
        )

    def calcCMat(self, callback=None, progressCallback=None) -> None:
        """The member's control matrix of Soapy's ``(n_acts, n_measurements)``
        interaction matrix, in Soapy's ``(n_measurements, n_acts)`` layout."""
        member = RECONSTRUCTORS.get(self.member_name, "Reconstructor.type")
        config = config_from_dict({"control": {"reconstructor": self.member_name}})
        made = member.from_config(config).control_matrix(
            np.asarray(self.interaction_matrix, dtype=float).T,
            self.slope_noise_variance,
            self._mode_variance,
        )
        self.control_matrix = np.ascontiguousarray(np.asarray(made.matrix, dtype=float).T)


def reconstructor_classes() -> dict[str, Any]:
    """Soapy class name -> a :class:`MemberReconstructor` for every registered member."""
    out = {}
    for name, _ in RECONSTRUCTORS:
        soapy_name = RECONSTRUCTORS.soapy_name(name)
        out[soapy_name] = type(
            soapy_name,
            (MemberReconstructor,),
            {"member_name": name, "__doc__": f"soapy_pwfs's {name} reconstructor in Soapy."},
        )
    return out
