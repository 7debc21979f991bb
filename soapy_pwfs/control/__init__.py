"""Interaction and control matrices, reconstruction schemes and the integrator."""

from soapy_pwfs.control.integrator import Integrator
from soapy_pwfs.control.reconstructor import ControlMatrix, svd_control_matrix
from soapy_pwfs.control.schemes import SCHEMES, Scheme, make_scheme

__all__ = ["SCHEMES", "ControlMatrix", "Integrator", "Scheme", "make_scheme", "svd_control_matrix"]
