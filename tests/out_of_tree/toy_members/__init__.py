"""A package outside soapy_pwfs that adds three members through its entry points.

``tests/test_entry_points.py`` installs it (a ``.dist-info`` with an
``entry_points.txt`` on a path entry) and runs its members through ``soapy_pwfs run``,
the photon stream and the Soapy plug-in. Nothing in soapy_pwfs names them.
"""
