"""The assembly: a configuration resolved into a plan, and the plan built into components.

``resolve(config) -> Plan`` (:mod:`soapy_pwfs.assembly.plan`) is the one road from
settings to components: validation, ``info``, the preflight checks, the build, the
photon stream and the Soapy plug-in read the plan.
"""

from soapy_pwfs.assembly.plan import (
    Plan,
    config_from_dict,
    load_config,
    load_plan,
    plan_from_dict,
    resolve,
)

__all__ = ["Plan", "config_from_dict", "load_config", "load_plan", "plan_from_dict", "resolve"]
