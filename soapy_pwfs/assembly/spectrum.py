"""The source spectrum inside the bands of a configuration: sample weights and channels.

With ``wfs.spectral_samples`` above 1, each band is sensed at several wavelengths (the
sensor member places the samples, :mod:`soapy_pwfs.optics.spectral`); this module gives
each sample its share of the band's photons from the source spectrum
(``photometry.model``, or the ``photometry.spectrum_csv`` table) and, for an
energy-resolving detector, each sample's true spectrum (its photons spread over its
sub-interval, from which every photon's true wavelength is drawn).
"""

from __future__ import annotations

from soapy_pwfs.config.schema import SimulationConfig
from soapy_pwfs.detectors.energy import SpectralChannels
from soapy_pwfs.errors import ConfigError, ParameterError
from soapy_pwfs.optics.spectral import SpectralSampling
from soapy_pwfs.physics.source_spectrum import (
    SpectralShape,
    SpectrumTable,
    channel_spectra,
    read_spectrum_csv,
    sample_weights,
    spectral_shape,
)


def source_spectrum_table(config: SimulationConfig) -> SpectrumTable | None:
    """The ``photometry.spectrum_csv`` table of a ``model: table`` configuration, or None.

    Raises
    ------
    ConfigError
        ``photometry.spectrum_csv`` given without ``model: table`` or missing with it,
        unreadable, or with bad values.
    """
    phot = config.photometry
    path = phot.spectrum_csv
    if phot.model != "table":
        if path is not None:
            raise ConfigError(
                "photometry.spectrum_csv",
                f"is used only by photometry.model: table (model is {phot.model!r}): "
                "remove it or set model: table",
            )
        return None
    if path is None:
        raise ConfigError(
            "photometry.spectrum_csv",
            "is required by photometry.model: table; give a CSV of wavelength_nm, photon_flux",
        )
    try:
        return read_spectrum_csv(path)
    except ParameterError as exc:
        raise ConfigError(f"photometry.{exc.parameter}", exc.reason) from None


def source_shape(config: SimulationConfig, table: SpectrumTable | None) -> SpectralShape | None:
    """The photon spectral shape of ``photometry`` (``table``: its CSV, already read).

    A ``photometry.photons_per_frame`` override keeps the model's shape inside the
    bands (it sets the totals only).
    """
    phot = config.photometry
    try:
        return spectral_shape(phot.model, phot.temperature_k, table)
    except ParameterError as exc:
        raise ConfigError(f"photometry.{exc.parameter}", exc.reason) from None


def weighted_sampling(
    sampling: SpectralSampling | None, shape: SpectralShape | None
) -> SpectralSampling | None:
    """The sensor's samples, each carrying the photons of its sub-interval."""
    if sampling is None:
        return None
    return sampling.with_weights(sample_weights(sampling, shape))


def spectral_channels(
    sampling: SpectralSampling | None, shape: SpectralShape | None
) -> SpectralChannels | None:
    """An energy-resolving detector's input channels: each sample's true spectrum
    (None without samples: the band-centre model keeps its flat-per-band confusion)."""
    if sampling is None:
        return None
    edges, cells = channel_spectra(sampling, shape)
    return SpectralChannels(sampling.band_of_sample, tuple(edges), tuple(cells), sampling.weights)
