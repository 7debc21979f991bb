"""The package version, in a module of its own so internal modules can read it without
importing the package face (``soapy_pwfs/__init__.py`` imports the loop, which imports
the builders: reading ``__version__`` from there would close an import circle)."""

__version__ = "0.1.0"
