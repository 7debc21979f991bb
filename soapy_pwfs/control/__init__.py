"""Control mathematics: control matrices, the integrator, on-line optical-gain compensation.

Plain arrays in, plain arrays out: the configuration side (which reconstructor, which
band reduction) is the families' (:mod:`soapy_pwfs.families`).
"""

from soapy_pwfs.control.integrator import Integrator
from soapy_pwfs.control.reconstructor import ControlMatrix, svd_control_matrix

__all__ = ["ControlMatrix", "Integrator", "svd_control_matrix"]
