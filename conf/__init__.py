"""The shipped configurations, installed as the package ``soapy_pwfs._conf``.

This folder holds YAML only; the file makes it a regular package so that an editable
install maps it like a wheel does (``pyproject.toml``: ``package-dir``). Read it through
:mod:`soapy_pwfs.interfaces.shipped` (``soapy_pwfs examples`` lists it).
"""
