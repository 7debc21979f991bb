"""The run's figures say what they show: labelled axes, the PSF's wavelength."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np

import soapy_pwfs.analysis.figures as figures


def _run(tmp_path, monkeypatch):
    """run_figures on a two-band run's telemetry; returns {file name: its axes}."""
    shown = {}

    def keep(fig, path):
        shown[path.name] = fig.axes
        figures.plt.close(fig)

    monkeypatch.setattr(figures, "save_and_close", keep)
    cfg = SimpleNamespace(
        name="two_band",
        loop=SimpleNamespace(burn_in_frames=2),
        science=SimpleNamespace(wavelength_nm=1650.0, padding=2),
        wfs=SimpleNamespace(wavelengths_nm=[500.0, 1700.0]),
        control=SimpleNamespace(scheme="combined"),
        photometry=SimpleNamespace(magnitude=10.0),
    )
    components = SimpleNamespace(
        config=cfg, control=SimpleNamespace(singular_values=np.linspace(1, 0.1, 9), n_removed=1)
    )
    result = SimpleNamespace(
        strehl=np.full(10, 0.5),
        long_exposure_strehl=0.5,
        residual_rms_nm=np.full(10, 100.0),
        long_exposure_psf=np.ones((64, 64)),
        last_frames=np.ones((2, 16, 16)),
    )
    figures.run_figures(tmp_path, components, result)
    return shown


def test_every_run_figure_axis_is_labelled(tmp_path, monkeypatch):
    shown = _run(tmp_path, monkeypatch)
    assert set(shown) >= {"strehl_vs_time.png", "psf_long_exposure.png", "wfs_frames.png"}
    for name, axes in shown.items():
        for ax in axes:
            if ax.get_label() == "<colorbar>":
                continue
            shared_x = name == "strehl_vs_time.png" and ax is axes[0]  # its x is the lower's
            assert ax.get_ylabel(), (name, ax.get_title())
            assert shared_x or ax.get_xlabel(), (name, ax.get_title())


def test_the_psf_names_its_wavelength(tmp_path, monkeypatch):
    (psf, *_) = _run(tmp_path, monkeypatch)["psf_long_exposure.png"]
    assert "1650 nm" in psf.get_title() and "1650 nm" in psf.get_xlabel()
