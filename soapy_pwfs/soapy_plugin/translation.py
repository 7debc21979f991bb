"""Soapy settings -> a soapy_pwfs configuration: the plug-in's translation table.

The plug-in builds its sensor the way soapy_pwfs's own loop does: a configuration,
resolved into a plan (:func:`soapy_pwfs.assembly.resolve`), then the assembly's
builders. This module is the only place that knows how Soapy names things: it turns
one WFS entry of a Soapy configuration (and the Sim and Telescope values it needs) into
the mapping :func:`soapy_pwfs.config.config_from_dict` reads, and names a plan's error
on the Soapy key the user wrote.

Photometry follows Soapy's conventions by default (``photometry_model: soapy``): every
band receives ``photometric_zp * 10**(-GSMag / 2.5)`` photons per m^2 per s over the
pupil mask, times ``exposureTime`` and ``throughput`` — what Soapy's own WFSs count
(they leave ``throughput`` out; the plug-in applies the key Soapy documents). With
``photometry_model: equal | stellar | blackbody`` soapy_pwfs's own photometry counts
them from ``GSMag`` and the band widths (``bandwidths_nm``, else Soapy's
``wvlBandWidth`` when the YAML sets it); ``photometric_zp`` is then refused.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from soapy_pwfs.assembly.plan import Plan, plan_from_dict
from soapy_pwfs.config.registry import DETECTORS, WAVEFRONT_SENSORS
from soapy_pwfs.errors import ConfigError
from soapy_pwfs.families.protocols import SoapySampledMember
from soapy_pwfs.soapy_plugin.keys import (
    MONOCHROMATIC,
    PLUGIN_SCHEMES,
    SoapyPluginError,
    as_list,
    declared_value,
    soapy_value_when_set,
)
from soapy_pwfs.soapy_plugin.members import (
    MemberKey,
    all_member_keys,
    keys_of_member,
    member_keys,
    soapy_wfs_types,
)

#: (Soapy WFS key, soapy_pwfs key) of the plug-in's own keys: a plan's error on the
#: right-hand key is reported on the left-hand one. The members' keys add theirs
#: (:func:`translation`): a plug-in key keeps soapy_pwfs's name (``dead_time_us``).
TRANSLATION: tuple[tuple[str, str], ...] = (
    ("wavelengths_nm", "wfs.wavelengths_nm"),
    ("bandwidths_nm", "wfs.bandwidths_nm"),
    ("detector", "detector.type"),
    ("scheme", "control.scheme"),
    ("scheme", "control.band_reduction"),
    ("scheme_band", "control.band"),
    ("GSMag", "photometry.magnitude"),
    ("throughput", "photometry.throughput"),
    ("photometry_model", "photometry.model"),
    ("reference_band", "photometry.reference_band"),
    ("temperature_k", "photometry.temperature_k"),
    ("photons_per_frame", "photometry.photons_per_frame"),
    ("noise_seed", "seed"),
    ("exposureTime", "loop.frame_rate_hz"),
    ("fftwThreads", "numerics.threads"),
    ("fftwFlag", "numerics.fft_planner"),
)


def translation() -> dict[str, str]:
    """soapy_pwfs key -> the Soapy WFS key that sets it: every registered member's keys,
    then :data:`TRANSLATION` (the first Soapy key where several set one of ours)."""
    out = {key.our_key: key.soapy for key in all_member_keys()}
    out.update({ours: theirs for theirs, ours in reversed(TRANSLATION)})
    return out


#: soapy_pwfs's own photometric models (anything else is Soapy's convention).
OUR_PHOTOMETRY = ("equal", "stellar", "blackbody")


def soapy_key(key: str, label: str) -> str:
    """The Soapy key (``WFS.0.amplitude_modulation``, as ``--set`` takes it) of a
    soapy_pwfs configuration key."""
    return f"{label}.{translation().get(key, key)}"


def exposure_time_s(wfs_config, sim_config) -> float:
    """WFS exposure: ``exposureTime``, or Soapy's ``loopTime`` when it is unset [s]."""
    return float(wfs_config.exposureTime or sim_config.loopTime)


def soapy_photons_per_band(
    wfs_config, n_bands: int, pupil_mask: np.ndarray, pixel_m: float, exposure_s: float
) -> np.ndarray:
    """Soapy's photometry: ``photometric_zp`` photons / m^2 / s / band from a magnitude-0
    star, over the pupil mask's area, for ``GSMag``, ``exposureTime`` and ``throughput``."""
    area_m2 = float(np.sum(pupil_mask)) * pixel_m**2
    photons = (
        float(wfs_config.photometric_zp)
        * area_m2
        * 10 ** (-float(wfs_config.GSMag) / 2.5)
        * exposure_s
        * float(wfs_config.throughput)
    )
    return np.full(n_bands, photons)


def configuration(
    soapy_config,
    wfs_config,
    settings: Mapping[str, Any],
    raw: Mapping[str, Any],
    waves: list[float],
    label: str,
    pupil_mask: np.ndarray,
) -> dict[str, Any]:
    """The soapy_pwfs configuration mapping of one Soapy WFS entry.

    Parameters
    ----------
    soapy_config : soapy.confParse.Config
        The whole Soapy configuration (Sim, Telescope, Atmosphere).
    wfs_config : soapy.confParse.WfsConfig
        This WFS's Soapy settings.
    settings : mapping
        The plug-in keys with defaults applied (:func:`plugin_settings`).
    raw : mapping
        The WFS entry as the YAML wrote it (to tell a key set from Soapy's default).
    waves : list of float
        Band centres, nm.
    label : str
        ``WFS.n`` (the ``--set`` spelling), for messages.
    pupil_mask : numpy.ndarray
        Soapy's pupil on the phase grid (its area sets Soapy's photometry).
    """
    sim, tel = soapy_config.sim, soapy_config.tel
    pupil_size = int(sim.pupilSize)
    wfs_type = {**soapy_wfs_types(), MONOCHROMATIC: "pyramid"}.get(str(wfs_config.type), "pyramid")
    detector = str(settings["detector"]).lower()
    if detector not in DETECTORS:
        raise SoapyPluginError(
            f"{label}.detector",
            f"must be one of {list(DETECTORS.names())} (got {settings['detector']!r})",
        )
    scheme = str(settings["scheme"])
    if scheme not in PLUGIN_SCHEMES:
        raise SoapyPluginError(
            f"{label}.scheme",
            f"must be one of {list(PLUGIN_SCHEMES)} (got {scheme!r}); Soapy's "
            "reconstructor does the reconstruction, so mmse is not offered here",
        )
    wfs_member = WAVEFRONT_SENSORS.get(wfs_type)
    if not isinstance(wfs_member, SoapySampledMember):
        raise SoapyPluginError(
            f"{label}.type",
            f"wfs.type {wfs_type} does not say how Soapy's pupilSize and nxSubaps sample it "
            "(its member needs a soapy_sampling(pupil_size, n_subaps) method)",
        )
    try:
        sampling = wfs_member.soapy_sampling(pupil_size, int(wfs_config.nxSubaps))
    except ConfigError as exc:
        raise SoapyPluginError(soapy_key(exc.key, label), exc.reason) from None
    _refuse_keys_of_other_detectors(wfs_config, raw, detector, label)
    _refuse_keys_of_other_types("wfs", wfs_type, wfs_config, raw, label)
    _refuse_keys_of_other_types("detector", detector, wfs_config, raw, label)
    exposure = exposure_time_s(wfs_config, sim)
    flag = str(wfs_config.fftwFlag).upper()
    data: dict[str, Any] = {
        "name": "soapy",  # a label only: Soapy keeps its own simName folder
        "seed": int(settings["noise_seed"]),
        "telescope": {
            "diameter_m": float(tel.telDiam),
            "central_obstruction": float(tel.obsDiam or 0.0) / float(tel.telDiam),
        },
        "wfs": {
            "type": wfs_type,
            "wavelengths_nm": waves,
            "bandwidths_nm": _band_widths(settings, raw, wfs_config, label),
            **member_section(keys_of_member("wfs", wfs_type), wfs_config, raw),
            **sampling,
        },
        "detector": {
            "type": detector,
            **member_section(keys_of_member("detector", detector), wfs_config, raw),
        },
        "photometry": _photometry(
            settings,
            raw,
            wfs_config,
            soapy_photons_per_band(
                wfs_config, len(waves), pupil_mask, float(tel.telDiam) / pupil_size, exposure
            ),
            label,
        ),
        "control": {"scheme": scheme, "band": int(settings["scheme_band"])},
        "loop": {"frame_rate_hz": 1.0 / exposure},
        # the plug-in's optics share Soapy's threads setting and planning rigour
        "numerics": {
            "precision": "single",
            "threads": max(int(wfs_config.fftwThreads or 1), 1),
            "fft_planner": "estimate" if flag == "FFTW_ESTIMATE" else "measure",
        },
        # Soapy's DM and reconstructor are used: one mode keeps the plan's basis check
        # out of the way
        "dm": {"n_modes": 1},
    }
    atmosphere = getattr(soapy_config, "atmos", None)
    if atmosphere is not None and getattr(atmosphere, "r0", None):
        data["atmosphere"] = {"r0_500nm_m": float(atmosphere.r0)}  # sampling advice
    return data


def member_section(keys: tuple[MemberKey, ...], wfs_config, raw: Mapping[str, Any]) -> dict:
    """A member's section from a Soapy WFS entry: each key it reads from Soapy (its own
    name, or Soapy's key), only where Soapy gives a value; the schema's defaults fill
    the rest."""
    out: dict[str, Any] = {}
    for key in keys:
        if key.use == "derived":
            continue
        if key.use == "plugin":
            value = declared_value(wfs_config, raw, key.soapy)
        elif key.use == "when_set":
            value = soapy_value_when_set(wfs_config, raw, key.soapy)
        else:
            value = getattr(wfs_config, key.soapy, None)
        if value is None:
            continue
        out[key.name] = as_list(value) if key.is_sequence else value
    return out


def _refuse_keys_of_other_types(section: str, chosen: str, wfs_config, raw, label: str) -> None:
    """A plug-in key of another wavefront-sensor or detector type, set away from that
    type's default, is an error naming it (the rule of soapy_pwfs's own YAML)."""
    mine = {k.soapy for k in keys_of_member(section, chosen)}
    registry = WAVEFRONT_SENSORS if section == "wfs" else DETECTORS
    for name, member in registry:
        for key in member_keys(section, member.Config):
            if key.use != "plugin" or key.soapy in mine:
                continue
            value = declared_value(wfs_config, raw, key.soapy)
            default = as_list(key.default) if key.is_sequence else key.default
            if value is None or (as_list(value) if key.is_sequence else value) == default:
                continue
            raise SoapyPluginError(
                f"{label}.{key.soapy}",
                f"is a key of {section} type {name}, which {chosen} does not use: remove it "
                f"(or set it to {key.default!r})",
            )


def _refuse_keys_of_other_detectors(wfs_config, raw, detector: str, label: str) -> None:
    """A Soapy key that other detector types read (``eReadNoise``) set away from Soapy's
    default, for a detector that has no such key, is an error naming it."""
    mine = {k.soapy for k in keys_of_member("detector", detector)}
    for key in all_member_keys():
        if key.section != "detector" or key.use == "plugin" or key.soapy in mine:
            continue
        value = soapy_value_when_set(wfs_config, raw, key.soapy)
        if value not in (None, 0, 0.0, False):
            owners = sorted(
                name
                for name, member in DETECTORS
                if key.soapy in {k.soapy for k in member_keys("detector", member.Config)}
            )
            raise SoapyPluginError(
                f"{label}.{key.soapy}",
                f"detector {detector} has no {key.name}: set 0, or a detector that has "
                f"one ({', '.join(owners)})",
            )


def _band_widths(settings, raw, wfs_config, label: str) -> list[float] | None:
    """``bandwidths_nm``, else Soapy's ``wvlBandWidth`` (one width for every band) when
    the YAML sets it, else None (10 % of each centre)."""
    widths = as_list(settings["bandwidths_nm"])
    if "wvlBandWidth" in raw:
        soapy_width = float(wfs_config.wvlBandWidth)
        if widths and any(float(w) != soapy_width for w in widths):
            raise SoapyPluginError(
                f"{label}.wvlBandWidth",
                f"{soapy_width:g} nm contradicts bandwidths_nm {widths}: give one of the two",
            )
        return widths or [soapy_width]
    return widths or None


def _photometry(settings, raw, wfs_config, soapy_photons: np.ndarray, label: str) -> dict:
    """The ``photometry`` section: Soapy's photons per band, an override, or our model."""
    model = str(settings["photometry_model"])
    override = as_list(settings["photons_per_frame"])
    if model not in (*OUR_PHOTOMETRY, "soapy"):
        raise SoapyPluginError(
            f"{label}.photometry_model",
            f"must be soapy or one of {list(OUR_PHOTOMETRY)} (got {model!r})",
        )
    out: dict[str, Any] = {"throughput": float(wfs_config.throughput)}
    if override:
        return out | {"photons_per_frame": override}
    if model == "soapy":
        return out | {"photons_per_frame": [float(p) for p in soapy_photons]}
    if "photometric_zp" in raw:
        raise SoapyPluginError(
            f"{label}.photometric_zp",
            f"is Soapy's zero point, used with photometry_model: soapy; photometry_model: "
            f"{model} counts photons from GSMag and the band widths: remove one of the two",
        )
    return out | {
        "magnitude": float(wfs_config.GSMag),
        "model": model,
        "reference_band": str(settings["reference_band"]),
        "temperature_k": settings["temperature_k"],
    }


def resolve_soapy(data: Mapping[str, Any], label: str) -> Plan:
    """:func:`~soapy_pwfs.assembly.plan_from_dict`, its errors named on Soapy's keys."""
    try:
        return plan_from_dict(data)
    except ConfigError as exc:
        raise SoapyPluginError(soapy_key(exc.key, label), exc.reason) from None


def in_soapy_terms(line: str, n_subaps: int) -> str:
    """A plan's warning with soapy_pwfs's sampling key in Soapy's: the plug-in's phase
    sampling is ``pupilSize / nxSubaps``, so ``wfs.oversampling >= N`` reads
    ``pupilSize >= N * nxSubaps``."""
    import re

    def needed(match: re.Match) -> str:
        factor = int(match.group(1))
        return f"pupilSize >= {factor * n_subaps} ({factor} x nxSubaps {n_subaps})"

    line = re.sub(r"wfs\.oversampling >= (\d+)", needed, line)
    return line.replace("wfs.oversampling", "pupilSize / nxSubaps")
