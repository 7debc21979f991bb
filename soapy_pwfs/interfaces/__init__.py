"""What surrounds a run for its user: preflight checks, shipped configurations, ``info``
and the run folder (the command line, :mod:`soapy_pwfs.cli`, and the Soapy plug-in,
:mod:`soapy_pwfs.soapy_plugin`, are its two doors).
"""
