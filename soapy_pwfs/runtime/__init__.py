"""The ground floor: the cache, compiled kernels, threads, stop requests, telemetry records.

Nothing here imports another soapy_pwfs package but :mod:`soapy_pwfs.errors`.
"""
