"""The physical models around the sensor: turbulence, mirrors, the science camera, the star's light.

The wavefront sensor's optics and its detectors have their own packages
(:mod:`soapy_pwfs.optics`, :mod:`soapy_pwfs.detectors`); these take plain parameters too.
"""
