"""Soapy adapter: the polychromatic MKID pyramid as a WFS class inside real Soapy runs.

This is the only module of the package that imports ``soapy`` (tested against soapy
0.15.0). It adds no optics of its own: every frame goes through soapy_pwfs's
:class:`~soapy_pwfs.optics.polychromatic.PolychromaticPyramid`, its detectors
(:class:`~soapy_pwfs.detectors.mkid.MKIDDetector`,
:class:`~soapy_pwfs.detectors.ccd.CCDDetector`), the band schemes of
:mod:`soapy_pwfs.control.schemes` and the slopes of :class:`~soapy_pwfs.sensor.PyramidSensor`.
Soapy keeps everything else: atmosphere, line of sight, DM, reconstructor, science
camera and loop.

Soapy facts this adapter relies on (read in soapy 0.15.0):

- ``Sim.aoinit`` resolves a WFS class with ``getattr(soapy.wfs, type)``; a dotted
  ``type`` fails, and the ``loadModule`` route is broken by a typo
  (``self.config.wfsss``), which surfaces as "No WFS of type X found". :func:`register`
  therefore adds the classes to ``soapy.wfs``.
- ``WfsConfig`` reads only keys listed in its class attribute ``optionalParams`` and
  silently drops the rest (the raw mapping stays in ``config.configDict``).
  :func:`register` declares the plug-in keys there and checks the raw mapping of each
  WFS of our type, so a misspelt key is an error naming it.
- A WFS frame receives ``los.phase`` in radians at the WFS ``wavelength``
  (``phs2Rad = 2 pi / (wavelength_m * 1e9)``); screens and DM shapes are nm, so the
  optical path is ``phase / phs2Rad`` nm whatever ``wavelength`` says.
- The interaction matrix is ``-frame(None, phase_correction=dm_shape, iMatFrame=True)``
  with ``photonNoise`` switched off by the WFS base class for those frames; the loop gain
  lives in the DM section and the MVM reconstructor conditions with the
  Reconstructor's ``svdConditioning`` (``numpy.linalg.pinv`` rcond, relative to the
  largest singular value).
"""

from __future__ import annotations

import difflib
import math
import warnings
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

try:
    import soapy
    import soapy.wfs
    from soapy import confParse
    from soapy.wfs.wfs import WFS as _SoapyWFS
except ImportError as _exc:  # pragma: no cover - exercised only without soapy
    raise ImportError(
        "soapy_pwfs.soapy_plugin needs soapy 0.15 (and astropy): "
        'pip install -e ".[soapy]" installs it with its GUI; the lean route is '
        "'pip install -e \".[test]\" && pip install --no-deps soapy==0.15.0' "
        "(see docs/soapy.md)"
    ) from _exc

from soapy_pwfs.cache import WisdomFile
from soapy_pwfs.control.schemes import make_scheme
from soapy_pwfs.detectors.ccd import CCDDetector
from soapy_pwfs.detectors.mkid import MKIDDetector
from soapy_pwfs.errors import ConfigError, ParameterError
from soapy_pwfs.optics.fft import FFTBackend
from soapy_pwfs.optics.geometry import make_geometry
from soapy_pwfs.optics.polychromatic import PolychromaticPyramid as _OurPyramid
from soapy_pwfs.photometry import photons_per_frame
from soapy_pwfs.sensor import PyramidSensor

#: Soapy release this adapter was written and tested against.
SOAPY_VERSION_TESTED = "0.15.0"

#: Schemes the adapter offers (``mmse`` is a reconstructor: Soapy's own reconstructor
#: does the reconstruction here).
PLUGIN_SCHEMES = ("single", "summed", "combined", "weighted")


class SoapyPluginError(ConfigError, confParse.ConfigurationError):
    """A Soapy WFS entry of our type is invalid; the message names the key to fix.

    Both a :class:`soapy_pwfs.errors.ConfigError` (our CLI prints it as one line) and a
    ``soapy.confParse.ConfigurationError`` (what Soapy users catch).
    """


@dataclass(frozen=True)
class PluginKey:
    """A key the plug-in adds to Soapy's ``WfsConfig``.

    Attributes
    ----------
    name : str
        YAML key (the name soapy_pwfs's own YAML uses for the same quantity).
    default : object
        Value when the key is absent.
    doc : str
        Meaning, with unit.
    """

    name: str
    default: Any
    doc: str


#: Keys the plug-in adds. Soapy's own keys that mean the same thing are used as they
#: are: ``wavelength``, ``nxSubaps``, ``amplitude_modulation`` (arcsec),
#: ``nb_modulation``, ``pupil_separation``, ``detector``, ``GSMag``, ``throughput``,
#: ``photonNoise``, ``eReadNoise``, ``exposureTime``, ``fftwThreads``, ``fftwFlag``.
PLUGIN_KEYS: tuple[PluginKey, ...] = (
    PluginKey("wavelengths_nm", None, "Band centres, nm, increasing; null: [wavelength]."),
    PluginKey("bandwidths_nm", None, "Band widths for photometry, nm; null: 10 % of centre."),
    PluginKey("scheme", "combined", "Band scheme: single, summed, combined or weighted."),
    PluginKey("scheme_band", 0, "Band used by the single scheme (0 = shortest)."),
    PluginKey("normalisation", "global", "Slope normalisation: global or local."),
    PluginKey("valid_threshold", 0.5, "Illuminated fraction for a valid detector pixel."),
    PluginKey("method", "separable", "Propagation: separable, shifted_mask or direct."),
    PluginKey("resolving_power", math.inf, "MKID R = E/dE at reference_wavelength_nm."),
    PluginKey("reference_wavelength_nm", 1000.0, "Wavelength where resolving_power holds, nm."),
    PluginKey(
        "resolution_scaling", "constant_energy_width", "constant_energy_width, constant_R, fano."
    ),
    PluginKey("dead_time_us", 0.0, "MKID non-paralyzable dead time, us."),
    PluginKey("pixel_yield", 1.0, "Fraction of working MKID pixels."),
    PluginKey("quantum_efficiency", 1.0, "QE, scalar or one per band."),
    PluginKey("hot_pixel_fraction", 0.0, "Fraction of alive MKID pixels that are hot."),
    PluginKey("hot_pixel_rate_hz", 1e4, "False count rate of a hot pixel, Hz."),
    PluginKey("dark_count_rate_hz", 0.0, "Dark count rate per MKID pixel, Hz."),
    PluginKey("map_seed", 0, "Seed of the static dead/hot pixel maps."),
    PluginKey("photometry_model", "equal", "equal (the paper), stellar or blackbody."),
    PluginKey("reference_band", "V", "Standard band of GSMag for the equal model."),
    PluginKey("temperature_k", None, "Blackbody temperature, K (blackbody model)."),
    PluginKey("photons_per_frame", None, "Override: photons per exposure per band."),
    PluginKey("noise_seed", 1, "Seed of the photon-noise generator."),
)

#: Soapy keys whose meaning we share but whose Soapy default is not ours: used only
#: when the YAML sets them (value: our default, or None for "derive").
_SHARED_WITH_OUR_DEFAULT = {"nb_modulation": None, "pupil_separation": 4, "detector": "MKID"}

#: Soapy settings this sensor cannot honour: (key, value that is fine, why).
_UNSUPPORTED = (
    ("lgs", None, "laser guide stars are not modelled by the plug-in"),
    ("GSHeight", 0, "the plug-in senses a natural guide star at infinity"),
    ("propagationMode", "Geometric", "the plug-in needs the geometric phase (los.phase)"),
    ("angleEquivNoise", 0, "use photonNoise: the plug-in draws the detector's own noise"),
    ("extendedObject", None, "extended objects are not modelled by the plug-in"),
)

_KEY_OF_PARAMETER = {
    "modulation_arcsec": "amplitude_modulation",
    "n_modulation_points": "nb_modulation",
    "pupil_separation_px": "pupil_separation",
    "detector_pupil_px": "nxSubaps",
    "wavelengths_nm": "wavelengths_nm",
    "wavelength_nm": "wavelengths_nm",
    "scheme": "scheme",
    "band": "scheme_band",
    "model": "photometry_model",
    "throughput": "throughput",
    "band_widths_nm": "bandwidths_nm",
    "temperature_k": "temperature_k",
    "magnitude": "GSMag",
    "threads": "fftwThreads",
}


def _soapy_key_names() -> set[str]:
    names = set(confParse.WfsConfig.requiredParams)
    names.update(p[0] for p in confParse.WfsConfig.optionalParams)
    names.update(confParse.WfsConfig.calculatedParams)
    return names


def _plugin_types() -> tuple[str, ...]:
    return ("PolychromaticPyramid", "MonochromaticPyramid")


def check_wfs_keys(raw: Mapping[str, Any], label: str = "WFS") -> None:
    """Raise :class:`SoapyPluginError` for a key neither Soapy nor the plug-in knows.

    Parameters
    ----------
    raw : mapping
        The WFS entry as read from the YAML (``config.configDict["WFS"][n]``).
    label : str
        How to name the entry in the message (``"WFS 0"``).
    """
    known = _soapy_key_names() | {k.name for k in PLUGIN_KEYS}
    for key in raw:
        if key not in known:
            close = difflib.get_close_matches(str(key), sorted(known), n=1, cutoff=0.6)
            hint = f"; did you mean {close[0]!r}?" if close else ""
            raise SoapyPluginError(
                f"{label}.{key}",
                f"unknown key for type {raw.get('type')!r} (Soapy would silently drop it)"
                f"{hint} Keys are listed in docs/soapy.md",
            )


# ----------------------------------------------------------------------------- registry

_REGISTERED: dict[str, Any] = {}


def register() -> None:
    """Make ``type: PolychromaticPyramid`` (and ``MonochromaticPyramid``) work in Soapy YAML.

    Adds the classes to ``soapy.wfs`` (where ``Sim.aoinit`` looks them up), declares
    :data:`PLUGIN_KEYS` in ``soapy.confParse.WfsConfig`` so Soapy keeps them, and makes
    Soapy check the raw keys of every WFS entry of our type when the configuration is
    loaded. Call it before ``soapy.Sim(config_file)``. Idempotent; :func:`unregister`
    undoes it.
    """
    if _REGISTERED:
        return
    if getattr(soapy, "__version__", None) != SOAPY_VERSION_TESTED:
        warnings.warn(
            f"soapy_pwfs's Soapy plug-in was tested with soapy {SOAPY_VERSION_TESTED}, "
            f"this is soapy {getattr(soapy, '__version__', '?')}",
            stacklevel=2,
        )
    cls = confParse.WfsConfig
    _REGISTERED["optional"] = list(cls.optionalParams)
    _REGISTERED["allowed"] = list(cls.allowedAttrs)
    _REGISTERED["load"] = cls.loadParams
    names = {p[0] for p in cls.optionalParams}
    for key in PLUGIN_KEYS:
        if key.name in names:  # a future Soapy key of the same name keeps Soapy's default
            continue
        # Declared with None so "absent" stays visible; our default is applied at init.
        cls.optionalParams.append((key.name, None))
        cls.allowedAttrs.append(key.name)
    original = _REGISTERED["load"]

    def load_params(self, configDict):
        raw = _raw_entry(configDict, self.N)
        if raw.get("type") in _plugin_types():
            label = "WFS" if self.N is None else f"WFS[{self.N}]"
            check_wfs_keys(raw, label)
        return original(self, configDict)

    cls.loadParams = load_params
    soapy.wfs.PolychromaticPyramid = PolychromaticPyramid
    soapy.wfs.MonochromaticPyramid = MonochromaticPyramid


def unregister() -> None:
    """Undo :func:`register` (for tests and for a clean Soapy in the same process)."""
    if not _REGISTERED:
        return
    cls = confParse.WfsConfig
    cls.optionalParams[:] = _REGISTERED["optional"]
    cls.allowedAttrs[:] = _REGISTERED["allowed"]
    cls.loadParams = _REGISTERED["load"]
    for name in _plugin_types():
        if getattr(soapy.wfs, name, None) is not None:
            delattr(soapy.wfs, name)
    _REGISTERED.clear()


def _raw_entry(config_dict: Mapping[str, Any], index: int | None) -> dict[str, Any]:
    """One WFS's raw keys: a YAML entry (index None) or a Python config's lists."""
    if not isinstance(config_dict, Mapping):
        return {}
    if index is None:
        return dict(config_dict)
    out = {}
    for key, value in config_dict.items():
        try:
            out[key] = value[index]
        except (TypeError, IndexError, KeyError):
            out[key] = value
    return out


def _raw_wfs(soapy_config, n_wfs: int) -> dict[str, Any]:
    """Raw YAML (or Python-config) keys of WFS ``n_wfs``; empty when not available."""
    config_dict = getattr(soapy_config, "configDict", None)
    if not isinstance(config_dict, Mapping) or "WFS" not in config_dict:
        return {}
    section = config_dict["WFS"]
    if isinstance(section, Mapping) and n_wfs in section and isinstance(section[n_wfs], Mapping):
        return dict(section[n_wfs])
    if isinstance(section, (list, tuple)) and n_wfs < len(section):
        return dict(section[n_wfs])
    if isinstance(section, Mapping):  # Python config: one list per key
        return _raw_entry(section, n_wfs)
    return {}


# ----------------------------------------------------------------------------- settings


def _soapy_default(name: str) -> Any:
    for key, default in confParse.WfsConfig.optionalParams:
        if key == name:
            return default
    return None


def plugin_settings(wfs_config, raw: Mapping[str, Any]) -> dict[str, Any]:
    """The plug-in's settings of one WFS, defaults applied.

    A plug-in key comes from the ``WfsConfig`` attribute when :func:`register` declared it
    (so ``sim.config.wfss[0].dead_time_us = 10`` before ``aoinit`` is honoured), else from
    the raw YAML entry (the ``loadModule`` route, where Soapy dropped the key). Soapy's own
    shared keys with another default (``nb_modulation``, ``pupil_separation``,
    ``detector``) count as set when the YAML names them or the attribute differs from
    Soapy's default.
    """
    settings: dict[str, Any] = {}
    for key in PLUGIN_KEYS:
        value = getattr(wfs_config, key.name, None) if key.name in wfs_config.__dict__ else None
        if value is None:
            value = raw.get(key.name)
        settings[key.name] = key.default if value is None else value
    for name, ours in _SHARED_WITH_OUR_DEFAULT.items():
        value = getattr(wfs_config, name, None)
        if name in raw:
            value = raw[name]
        elif value == _soapy_default(name):
            value = ours
        settings[name] = value
    return settings


def _check_unsupported(wfs_config, raw: Mapping[str, Any], label: str) -> None:
    for name, fine, why in _UNSUPPORTED:
        value = raw[name] if name in raw else getattr(wfs_config, name, fine)
        harmless = value == fine or (fine in (None, 0) and value in (None, 0, False))
        if not harmless:
            raise SoapyPluginError(f"{label}.{name}", f"{why} (got {value!r})")
    remove_tt = raw.get("removeTT", False)
    if remove_tt not in (False, "False", None):
        raise SoapyPluginError(
            f"{label}.removeTT", f"not applied by the plug-in: remove it (got {remove_tt!r})"
        )


def _band_widths_nm(settings: Mapping[str, Any], waves: Sequence[float]) -> list[float]:
    """One width per band [nm] (photometry and MKID band confusion); default 10 %."""
    widths = _as_list(settings["bandwidths_nm"]) or [0.1 * w for w in waves]
    return widths * len(waves) if len(widths) == 1 else widths


def _as_list(value: Any) -> list:
    if value is None:
        return []
    if isinstance(value, (list, tuple, np.ndarray)):
        return list(value)
    return [value]


# ----------------------------------------------------------------------------- the WFS


class PolychromaticPyramid(_SoapyWFS):
    """Soapy WFS: polychromatic pyramid read by an MKID (or CCD), soapy_pwfs inside.

    Follows Soapy's WFS contract: built by ``Sim.aoinit`` as
    ``PolychromaticPyramid(soapy_config, n_wfs, mask)``; ``frame(scrns, correction,
    read, iMatFrame)`` runs the base class's line of sight, then
    :meth:`calcFocalPlane` (our optics), :meth:`integrateDetectorPlane`,
    :meth:`readDetectorPlane` (our detector; photon noise only when ``photonNoise`` and
    not an interaction-matrix frame) and :meth:`calculateSlopes` (our band scheme and
    slopes). ``n_measurements`` is the slope-vector length.

    Attributes
    ----------
    pyramid : soapy_pwfs.optics.polychromatic.PolychromaticPyramid
        The optics.
    sensor : soapy_pwfs.sensor.PyramidSensor
        Optics + detector + scheme + slopes, the object soapy_pwfs's own loop uses.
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
        label = f"WFS[{self.n_wfs}]"
        raw = _raw_wfs(self.soapy_config, self.n_wfs)
        if raw:
            check_wfs_keys(raw, label)
        _check_unsupported(self.config, raw, label)
        if self.soapy_config.sim.wfsMP:
            raise SoapyPluginError(
                "wfsMP",
                "set it False: soapy 0.15's multiprocessing WFS path reads wfs.LGS, which no "
                "Soapy WFS has, and a forked WFS would not advance its photon-noise generator",
            )
        self.settings = plugin_settings(self.config, raw)
        try:
            self._build(label)
        except ParameterError as exc:
            key = _KEY_OF_PARAMETER.get(exc.parameter, exc.parameter)
            raise SoapyPluginError(f"{label}.{key}", exc.reason) from None
        except ValueError as exc:
            if isinstance(exc, ConfigError):
                raise
            raise SoapyPluginError(label, str(exc)) from None

    def _wavelengths_nm(self, label: str) -> list[float]:
        soapy_nm = float(self.config.wavelength) * 1e9
        waves = _as_list(self.settings["wavelengths_nm"])
        if self._monochromatic:
            if waves and (len(waves) != 1 or abs(float(waves[0]) - soapy_nm) > 1e-6):
                raise SoapyPluginError(
                    f"{label}.wavelengths_nm",
                    "MonochromaticPyramid senses at 'wavelength'; use PolychromaticPyramid "
                    "for several bands",
                )
            return [soapy_nm]
        return [float(w) for w in waves] if waves else [soapy_nm]

    def _build(self, label: str) -> None:
        s = self.settings
        sim = self.soapy_config.sim
        waves = self._wavelengths_nm(label)
        n_bands = len(waves)
        pupil_size = int(sim.pupilSize)
        n_det = int(self.config.nxSubaps)
        if n_det < 2 or pupil_size % n_det:
            raise SoapyPluginError(
                f"{label}.nxSubaps",
                f"must divide Sim pupilSize ({pupil_size}) into whole phase pixels per "
                f"detector pixel (got {n_det}); e.g. nxSubaps: {max(pupil_size // 2, 2)}",
            )
        geometry = make_geometry(n_det, pupil_size // n_det, int(s["pupil_separation"]))
        pad = int(sim.simPad)
        self._crop = (slice(pad, pad + pupil_size), slice(pad, pad + pupil_size))
        pupil = np.asarray(self.mask, dtype=float)[self._crop]
        flag = str(self.config.fftwFlag).upper()
        backend = FFTBackend(
            precision="single",
            threads=max(int(self.config.fftwThreads or 1), 1),
            planner="estimate" if flag == "FFTW_ESTIMATE" else "measure",
            wisdom=WisdomFile.default("single"),
        )
        points = s["nb_modulation"]
        if isinstance(points, (list, tuple)) and len(points) == 1:
            points = points[0]
        self.pyramid = _OurPyramid(
            waves,
            float(self.soapy_config.tel.telDiam),
            float(self.config.amplitude_modulation),
            geometry,
            pupil=pupil,
            n_modulation_points=points,
            backend=backend,
            method=str(s["method"]),
        )
        detector_type = str(s["detector"]).lower()
        if detector_type not in ("mkid", "ccd"):
            raise SoapyPluginError(
                f"{label}.detector", f"must be MKID or CCD (got {s['detector']!r})"
            )
        shape = (geometry.detector_size_px,) * 2
        self.exposure_time_s = float(self.config.exposureTime or sim.loopTime)
        qe = s["quantum_efficiency"]
        read_noise = float(self.config.eReadNoise or 0.0)
        if detector_type == "ccd":
            self.detector = CCDDetector(
                shape, self.exposure_time_s, read_noise_e=read_noise, quantum_efficiency=qe
            )
        else:
            if read_noise:
                raise SoapyPluginError(
                    f"{label}.eReadNoise", "an MKID has no read noise: set 0 or detector: CCD"
                )
            self.detector = MKIDDetector(
                shape,
                waves,
                self.exposure_time_s,
                resolving_power=float(s["resolving_power"]),
                reference_wavelength_nm=float(s["reference_wavelength_nm"]),
                resolution_scaling=str(s["resolution_scaling"]),
                band_widths_nm=_band_widths_nm(s, waves),
                dead_time_us=float(s["dead_time_us"]),
                pixel_yield=float(s["pixel_yield"]),
                quantum_efficiency=qe,
                hot_pixel_fraction=float(s["hot_pixel_fraction"]),
                hot_pixel_rate_hz=float(s["hot_pixel_rate_hz"]),
                dark_count_rate_hz=float(s["dark_count_rate_hz"]),
                rng=np.random.default_rng(int(s["map_seed"])),
            )
        scheme_name = "single" if self._monochromatic else str(s["scheme"])
        if scheme_name not in PLUGIN_SCHEMES:
            raise SoapyPluginError(
                f"{label}.scheme",
                f"must be one of {list(PLUGIN_SCHEMES)} (got {scheme_name!r}); Soapy's "
                "reconstructor does the reconstruction, so mmse is not offered here",
            )
        if detector_type == "ccd" and not (
            scheme_name == "summed" or (scheme_name == "single" and n_bands == 1)
        ):
            raise SoapyPluginError(
                f"{label}.scheme",
                f"a CCD sees the bands summed: use 'summed' (got {scheme_name!r})",
            )
        scheme = make_scheme(scheme_name, int(s["scheme_band"]), n_bands)
        self.photons_per_band = self._photons(waves, label)
        self.sensor = PyramidSensor(
            self.pyramid,
            self.detector,
            self.photons_per_band,
            scheme,
            str(s["normalisation"]),
            float(s["valid_threshold"]),
            photon_noise=True,
        )
        self.row_weights = (
            1.0 / np.sqrt(self.sensor.slope_noise_variance()) if scheme.noise_weighted else None
        )
        self.n_measurements = int(self.sensor.n_slopes)
        self.rng = np.random.default_rng([int(s["noise_seed"]), self.n_wfs])
        self._loop_fraction = min(float(sim.loopTime) / self.exposure_time_s, 1.0)
        n_out = self.detector.n_output_bands
        self._exposure = np.zeros((n_bands, *shape))
        self.photon_plane = np.zeros((n_bands, *shape))
        self.detector_frames = np.zeros((n_out, *shape))
        self.wfsDetectorPlane = np.zeros(shape, dtype=np.float32)
        self.slopes = np.zeros(self.n_measurements)

    def _photons(self, waves: list[float], label: str) -> np.ndarray:
        s = self.settings
        override = _as_list(s["photons_per_frame"])
        if override:
            if len(override) == 1:
                override = override * len(waves)
            if len(override) != len(waves) or any(float(v) < 0 for v in override):
                raise SoapyPluginError(
                    f"{label}.photons_per_frame",
                    f"needs one value >= 0 per band ({len(waves)}) (got {override})",
                )
            return np.asarray(override, dtype=float)
        widths = _band_widths_nm(s, waves)
        tel = self.soapy_config.tel
        return photons_per_frame(
            float(self.config.GSMag),
            waves,
            widths,
            model=str(s["photometry_model"]),
            diameter_m=float(tel.telDiam),
            central_obstruction=float(tel.obsDiam or 0.0) / float(tel.telDiam),
            frame_time_s=self.exposure_time_s,
            throughput=float(self.config.throughput),
            temperature_k=s["temperature_k"],
            reference_band=str(s["reference_band"]),
        )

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
        if noisy:
            frames = self.detector.detect(self._exposure, self.rng)
        else:
            frames = self.detector.expected_counts(self._exposure)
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


class MonochromaticPyramid(PolychromaticPyramid):
    """One band at Soapy's ``wavelength``: our monochromatic pyramid + detector in Soapy.

    Also importable as :data:`Pyramid` (``loadModule: soapy_pwfs.soapy_plugin`` with
    ``type: Pyramid``); :func:`register` adds it to ``soapy.wfs`` as
    ``MonochromaticPyramid`` because ``soapy.wfs.Pyramid`` is Soapy's own class.
    """

    _monochromatic = True


#: Monochromatic alias (the name soapy_pwfs uses for its monochromatic pyramid).
Pyramid = MonochromaticPyramid


# ----------------------------------------------------------------------------- running


@dataclass(frozen=True)
class SoapyRunResult:
    """What :func:`run_soapy` measured.

    Attributes
    ----------
    long_strehl : numpy.ndarray
        Final long-exposure Strehl of each science camera.
    inst_strehl : numpy.ndarray
        (camera, frame) instantaneous Strehl.
    frames : int
    seconds_per_frame : float
        Loop wall time / frames (excludes set-up and the interaction matrix).
    setup_s : float
        aoinit + interaction and control matrices, s.
    wfs_types : tuple of str
    """

    long_strehl: np.ndarray
    inst_strehl: np.ndarray
    frames: int
    seconds_per_frame: float
    setup_s: float
    wfs_types: tuple[str, ...]


def apply_overrides(config_dict: dict, overrides: Mapping[str, Any]) -> dict:
    """Set ``{"WFS.0.scheme": "summed", "nIters": 100}`` style keys in a raw Soapy config.

    Dotted paths walk the YAML mapping (a numeric part indexes Soapy's ``0:`` entries).
    A path whose parent section does not exist is an error naming it.
    """
    out = dict(config_dict)
    for path, value in overrides.items():
        parts = str(path).split(".")
        node = out
        for i, part in enumerate(parts[:-1]):
            key: Any = int(part) if part.isdigit() and int(part) in node else part
            if key not in node or not isinstance(node[key], Mapping):
                raise SoapyPluginError(
                    ".".join(parts[: i + 1]), f"no such section in the Soapy config ({path})"
                )
            node[key] = dict(node[key])
            node = node[key]
        node[parts[-1]] = value
    return out


def load_sim(
    config_file: str,
    overrides: Mapping[str, Any] | None = None,
    verbosity: int | None = None,
):
    """Register the plug-in and build a ``soapy.Sim`` from a plain Soapy YAML file.

    Parameters
    ----------
    config_file : str
        Soapy YAML (or Python) configuration.
    overrides : mapping, optional
        Dotted keys to change before Soapy parses the file (see :func:`apply_overrides`).
        The changed YAML lives in a temporary folder for as long as the returned
        simulation does: Soapy copies its configuration file into ``simName/<time>/``
        during ``aoinit``, long after it has read it.
    verbosity : int, optional
        Soapy's logging level (0 silent).

    Notes
    -----
    With ``simName`` set, Soapy's ``makeIMat()`` (no ``forceNew=True``) loads
    ``simName/iMat.fits`` whenever its size matches, even if it was made for another
    sensor; the returned simulation warns (``logging``) when that is about to happen.
    """
    import os
    import tempfile

    import yaml

    register()
    path = str(config_file)
    kept = None
    is_yaml = path.endswith((".yaml", ".yml"))
    if overrides and not is_yaml:
        raise SoapyPluginError(path, "overrides need a YAML Soapy config")
    if is_yaml:
        with open(path) as handle:
            raw = yaml.safe_load(handle)
        _check_sections(raw, path)
    if overrides:
        raw = apply_overrides(raw, overrides)
        # removed when the simulation is collected (TemporaryDirectory's finaliser)
        kept = tempfile.TemporaryDirectory(prefix="soapy_pwfs_")
        changed = f"{kept.name}/{os.path.basename(path)}"
        with open(changed, "w") as handle:
            yaml.safe_dump(raw, handle)
        path = changed
    try:
        try:
            sim = soapy.Sim(path)
        except KeyError as exc:  # Soapy indexes its sections and keys without a check
            raise SoapyPluginError(
                str(exc.args[0] if exc.args else exc),
                f"missing from the Soapy configuration {config_file} (Soapy needs it)",
            ) from None
    except BaseException:
        if kept is not None:
            kept.cleanup()
        raise
    sim._soapy_pwfs_config_folder = kept
    if verbosity is not None:
        sim.config.sim.verbosity = int(verbosity)
    _warn_on_saved_matrix(sim)
    return sim


#: Sections Soapy 0.15 reads without a default (a missing one is a KeyError inside it).
SOAPY_SECTIONS = ("Telescope", "Atmosphere", "WFS", "DM", "Science", "Reconstructor")


def _check_sections(raw: Any, path: str) -> None:
    """A Soapy YAML must be a mapping holding every section Soapy requires."""
    if not isinstance(raw, Mapping):
        raise SoapyPluginError(path, "a Soapy configuration must be a YAML mapping")
    missing = [name for name in SOAPY_SECTIONS if name not in raw]
    if missing:
        raise SoapyPluginError(
            missing[0],
            f"section missing from the Soapy configuration {path} (Soapy needs "
            f"{', '.join(SOAPY_SECTIONS)}; see conf/soapy/mkid_pwfs.yaml)",
        )


def _warn_on_saved_matrix(sim) -> None:
    """Make ``sim.makeIMat()`` warn before it reuses a saved interaction matrix."""
    import logging
    import os

    plain = sim.makeIMat

    def make_imat(forceNew=False, *args, **kwargs):
        name = sim.config.sim.simName
        if not forceNew and name is not None and os.path.exists(os.path.join(name, "iMat.fits")):
            logging.getLogger(__name__).warning(
                "makeIMat() without forceNew=True loads %s (Soapy reuses any saved "
                "matrix of the right size, even one made for another sensor or "
                "another soapy_pwfs setting); pass forceNew=True after changing the WFS",
                os.path.join(name, "iMat.fits"),
            )
        return plain(forceNew, *args, **kwargs)

    sim.makeIMat = make_imat


def run_soapy(
    config_file: str,
    overrides: Mapping[str, Any] | None = None,
    verbosity: int | None = None,
) -> tuple[Any, SoapyRunResult]:
    """Run a Soapy configuration with the plug-in registered: aoinit, iMat, loop.

    Returns the ``soapy.Sim`` and a :class:`SoapyRunResult`.
    """
    import time

    sim = load_sim(config_file, overrides, verbosity)
    t0 = time.perf_counter()
    sim.aoinit()
    sim.makeIMat(forceNew=True)
    setup = time.perf_counter() - t0
    t0 = time.perf_counter()
    sim.aoloop()
    loop_s = time.perf_counter() - t0
    n = int(sim.config.sim.nIters)
    types = tuple(str(w.type) for w in sim.config.wfss)
    long_strehl = np.array([sim.longStrehl[i][-1] for i in range(sim.config.sim.nSci)])
    return sim, SoapyRunResult(
        long_strehl, np.asarray(sim.instStrehl), n, loop_s / max(n, 1), setup, types
    )


def removed_by_conditioning(interaction: np.ndarray, rcond: float) -> tuple[int, tuple[int, ...]]:
    """What ``numpy.linalg.pinv(interaction, rcond)`` (Soapy's MVM) throws away.

    Parameters
    ----------
    interaction : numpy.ndarray
        Soapy's (n_modes, n_slopes) interaction matrix (``sim.recon.interaction_matrix``).
    rcond : float
        Soapy's ``svdConditioning``.

    Returns
    -------
    n_removed : int
        Singular values below ``rcond * s_max`` (zeroed).
    modes : tuple of int
        DM modes (0 = first) with more than half their weight in the removed subspace.
    """
    u, s, _vt = np.linalg.svd(np.asarray(interaction, dtype=float), full_matrices=False)
    removed = s <= rcond * s[0]
    weight = np.sum(u[:, removed] ** 2, axis=1)  # per DM mode (row of Soapy's iMat)
    return int(removed.sum()), tuple(int(i) for i in np.flatnonzero(weight > 0.5))


def conditioning_for_count(interaction: np.ndarray, n_zeroed: int) -> float:
    """Soapy ``svdConditioning`` that zeroes exactly the ``n_zeroed`` smallest singular values."""
    s = np.linalg.svd(np.asarray(interaction, dtype=float), compute_uv=False)
    if not 0 <= n_zeroed < len(s):
        raise ParameterError("n_zeroed", f"must be in [0, {len(s) - 1}] (got {n_zeroed})")
    if n_zeroed == 0:
        return 0.0
    cut = len(s) - n_zeroed  # s[cut] is the largest zeroed value, s[cut-1] the smallest kept
    return float(np.sqrt(s[cut] * s[cut - 1]) / s[0])
