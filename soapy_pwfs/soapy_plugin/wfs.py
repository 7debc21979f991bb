"""The Soapy WFS classes: soapy_pwfs's sensor inside Soapy's WFS contract."""

from __future__ import annotations

import warnings

import numpy as np
from soapy.wfs.wfs import WFS as _SoapyWFS

from soapy_pwfs.assembly.build import build_detector, build_optics, build_sensor
from soapy_pwfs.errors import ConfigError
from soapy_pwfs.soapy_plugin.keys import (
    MONOCHROMATIC,
    SoapyPluginError,
    as_list,
    check_unsupported,
    check_wfs_keys,
    plugin_settings,
    raw_wfs,
)
from soapy_pwfs.soapy_plugin.members import soapy_wfs_types
from soapy_pwfs.soapy_plugin.translation import (
    configuration,
    exposure_time_s,
    in_soapy_terms,
    resolve_soapy,
    soapy_key,
)


class MemberWFS(_SoapyWFS):
    """Soapy WFS: a soapy_pwfs wavefront sensor and detector, soapy_pwfs inside.

    Each registered wavefront sensor runs as a subclass named for it
    (:func:`wfs_classes`); its type and the detector's come from Soapy's ``type`` and
    ``detector`` keys.

    Follows Soapy's WFS contract: built by ``Sim.aoinit`` as
    ``PolychromaticPyramid(soapy_config, n_wfs, mask)``; ``frame(scrns, correction,
    read, iMatFrame)`` runs the base class's line of sight, then
    :meth:`calcFocalPlane` (our optics), :meth:`integrateDetectorPlane`,
    :meth:`readDetectorPlane` (our detector; photon noise only when ``photonNoise`` and
    not an interaction-matrix frame) and :meth:`calculateSlopes` (our band scheme and
    slopes). ``n_measurements`` is the slope-vector length.

    Attributes
    ----------
    plan : soapy_pwfs.assembly.Plan
        The soapy_pwfs plan the Soapy settings translate into.
    pyramid : soapy_pwfs.optics.polychromatic.PolychromaticPyramid
        The optics.
    sensor : soapy_pwfs.families.sensor.PolychromaticSensor
        Optics + detector + band reduction + slopes, the object soapy_pwfs's own loop
        uses, built by the same builders.
    settings : dict
        Plug-in settings with defaults applied.
    detector_frames : numpy.ndarray
        Last read detector cube (band, y, x), counts.
    wfsDetectorPlane : numpy.ndarray
        Last read detector image summed over bands, (y, x), counts (what Soapy shows).
    slopes : numpy.ndarray
        Last slope vector (for ``weighted``: multiplied by 1 / noise std).
    """

    #: Fixed for the monochromatic alias.
    _monochromatic = False

    def __init__(self, soapy_config, n_wfs: int = 0, mask: np.ndarray | None = None) -> None:
        self.n_wfs = int(n_wfs)
        super().__init__(soapy_config, n_wfs=n_wfs, mask=mask)

    # -- initialisation (called by the base __init__) ---------------------------------

    def calcInitParams(self, phaseSize=None) -> None:
        """Build the soapy_pwfs sensor from the Soapy configuration."""
        super().calcInitParams()
        label = f"WFS.{self.n_wfs}"
        raw = raw_wfs(self.soapy_config, self.n_wfs)
        if raw:
            check_wfs_keys(raw, label)
        check_unsupported(self.config, raw, label)
        if self.soapy_config.sim.wfsMP:
            raise SoapyPluginError(
                "wfsMP",
                "set it False: soapy 0.15's multiprocessing WFS path reads wfs.LGS, which no "
                "Soapy WFS has, and a forked WFS would not advance its photon-noise generator",
            )
        self.settings = plugin_settings(self.config, raw)
        self._raw = raw
        self._build(label)

    def _wavelengths_nm(self, label: str) -> list[float]:
        soapy_nm = float(self.config.wavelength) * 1e9
        waves = as_list(self.settings["wavelengths_nm"])
        if self._monochromatic:
            if waves and (len(waves) != 1 or abs(float(waves[0]) - soapy_nm) > 1e-6):
                raise SoapyPluginError(
                    f"{label}.wavelengths_nm",
                    "MonochromaticPyramid senses at 'wavelength'; use PolychromaticPyramid "
                    "for several bands",
                )
            return [soapy_nm]
        try:
            return [float(w) for w in waves] if waves else [soapy_nm]
        except (TypeError, ValueError):
            raise SoapyPluginError(
                f"{label}.wavelengths_nm",
                f"must be a list of wavelengths in nm, e.g. [500, 1700] (got {waves!r})",
            ) from None

    def _build(self, label: str) -> None:
        """Translate the Soapy settings, resolve them into a plan, build with the plan."""
        sim = self.soapy_config.sim
        pupil_size, pad = int(sim.pupilSize), int(sim.simPad)
        self._crop = (slice(pad, pad + pupil_size), slice(pad, pad + pupil_size))
        pupil = np.asarray(self.mask, dtype=float)[self._crop]
        if self._monochromatic:
            self.settings = {**self.settings, "scheme": "single", "scheme_band": 0}
        data = configuration(
            self.soapy_config,
            self.config,
            self.settings,
            self._raw,
            self._wavelengths_nm(label),
            label,
            pupil,
        )
        self.plan = resolve_soapy(data, label)
        n_subaps = int(self.config.nxSubaps)
        for line in self.plan.warnings:
            line = in_soapy_terms(line, n_subaps)
            warnings.warn(f"soapy_pwfs plug-in, {label}: {line}", stacklevel=2)
        try:
            _, self.pyramid = build_optics(self.plan, pupil=pupil)
            self.detector = build_detector(self.plan)
            self.sensor = build_sensor(self.plan, self.pyramid, self.detector)
        except ConfigError as exc:
            raise SoapyPluginError(soapy_key(exc.key, label), exc.reason) from None
        self.exposure_time_s = exposure_time_s(self.config, sim)
        self.photons_per_band = self.sensor.photons_per_band
        self._photometry_state = self._photometry_inputs()
        self.row_weights = (
            1.0 / np.sqrt(self.sensor.slope_noise_variance())
            if self.plan.scheme.noise_weighted
            else None
        )
        self.n_measurements = int(self.sensor.n_slopes)
        self.rng = np.random.default_rng([int(self.settings["noise_seed"]), self.n_wfs])
        self._loop_fraction = min(float(sim.loopTime) / self.exposure_time_s, 1.0)
        shape = self.detector.shape
        # what the sensor's photons are: a band's (or spectral sample's) image, or with
        # dead time each modulation point's, which the detector takes one by one
        arriving = np.shape(self.sensor.photons(np.zeros(np.shape(self.sensor.optics.pupil))))
        self._exposure = np.zeros(arriving)
        self.photon_plane = np.zeros(arriving)
        self.detector_frames = np.zeros((self.detector.n_output_bands, *shape))
        self.wfsDetectorPlane = np.zeros(shape, dtype=np.float32)
        self.slopes = np.zeros(self.n_measurements)

    def _photometry_inputs(self) -> tuple:
        """The Soapy values the photons per band follow during a run."""
        c = self.config
        return (c.GSMag, c.photometric_zp, c.throughput, c.exposureTime)

    def _follow_photometry(self) -> None:
        """Recount the photons when ``GSMag`` (or the zero point, throughput, exposure)
        changed since the last frame, as Soapy's own WFSs read them every frame."""
        state = self._photometry_inputs()
        if state == self._photometry_state:
            return
        label = f"WFS.{self.n_wfs}"
        sim = self.soapy_config.sim
        data = configuration(
            self.soapy_config,
            self.config,
            self.settings,
            self._raw,
            list(self.plan.config.wfs.wavelengths_nm),
            label,
            np.asarray(self.mask, dtype=float)[self._crop],
        )
        photons = resolve_soapy(data, label).photons_per_band
        self.sensor.photons_per_band = np.asarray(photons, dtype=float)
        self.photons_per_band = self.sensor.photons_per_band
        self.exposure_time_s = exposure_time_s(self.config, sim)
        self._loop_fraction = min(float(sim.loopTime) / self.exposure_time_s, 1.0)
        self._photometry_state = state

    def initFFTs(self) -> None:
        """Nothing: our pyramid owns its FFT plans."""

    def allocDataArrays(self) -> None:
        """Nothing: buffers are made with the sensor in :meth:`calcInitParams`."""

    # -- one frame ---------------------------------------------------------------------

    def opd_nm(self, los=None) -> np.ndarray:
        """Residual optical path on the pupil grid, nm (``los.phase / phs2Rad``)."""
        los = self.los if los is None else los
        return np.asarray(los.phase, dtype=float)[self._crop] / los.phs2Rad

    def calcFocalPlane(self, intensity=1, los=None) -> None:
        """Mean photons per pixel and band arriving at the detector this loop step."""
        self._follow_photometry()
        self.photon_plane = self.sensor.photons(self.opd_nm(los)) * float(intensity)

    def integrateDetectorPlane(self) -> None:
        """Add this loop step's photons to the exposure (the whole exposure for iMats)."""
        if self.iMat:
            self._exposure[:] = self.photon_plane
        else:
            self._exposure += self.photon_plane * self._loop_fraction

    def readDetectorPlane(self) -> None:
        """Detect the exposure: photon noise only when ``photonNoise`` and not an iMat."""
        noisy = bool(self.config.photonNoise) and not self.iMat
        # through the sensor: with dead time the exposure holds each modulation point
        frames = self.sensor.detect_frames(self._exposure, self.rng if noisy else None)
        self.detector_frames = frames
        self.wfsDetectorPlane = frames.sum(axis=0).astype(np.float32)
        self._exposure[:] = 0.0

    def calculateSlopes(self) -> None:
        """Band scheme and reference-subtracted slopes of the last read frames."""
        slopes = self.sensor.slopes_from_frames(self.detector_frames)
        if self.row_weights is not None:
            slopes = slopes * self.row_weights
        self.slopes = slopes

    def zeroData(self, detector=True, FP=True) -> None:
        """Nothing: the exposure is cleared when it is read."""


class PolychromaticPyramid(MemberWFS):
    """Soapy WFS: polychromatic pyramid read by an MKID (or CCD), soapy_pwfs inside."""


def wfs_classes() -> dict[str, type]:
    """Soapy class name -> a :class:`MemberWFS` for every registered wavefront sensor
    (the pyramid's :class:`PolychromaticPyramid`, and its one-band alias)."""
    out: dict[str, type] = {}
    for soapy_name, member in soapy_wfs_types().items():
        if soapy_name == PolychromaticPyramid.__name__:
            out[soapy_name] = PolychromaticPyramid
            continue
        out[soapy_name] = type(
            soapy_name,
            (MemberWFS,),
            {"__doc__": f"Soapy WFS: soapy_pwfs's {member} sensor and detector inside."},
        )
    out[MONOCHROMATIC] = MonochromaticPyramid
    return out


class MonochromaticPyramid(PolychromaticPyramid):
    """One band at Soapy's ``wavelength``: our monochromatic pyramid + detector in Soapy.

    Also importable as :data:`Pyramid` (``loadModule: soapy_pwfs.soapy_plugin`` with
    ``type: Pyramid``); :func:`register` adds it to ``soapy.wfs`` as
    ``MonochromaticPyramid`` because ``soapy.wfs.Pyramid`` is Soapy's own class.
    """

    _monochromatic = True


#: Monochromatic alias (the name soapy_pwfs uses for its monochromatic pyramid).
Pyramid = MonochromaticPyramid
