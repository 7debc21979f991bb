"""Photon tables: true and measured wavelengths, NPZ and the MKIDPipeline HDF5 layout."""

from __future__ import annotations

import numpy as np
import pytest

from soapy_pwfs.detectors.energy import SpectralChannels
from soapy_pwfs.detectors.mkid import MKIDDetector
from soapy_pwfs.stream.photon_table import (
    COLUMNS,
    FORMAT_VERSION,
    MKID_PIPELINE_DTYPE,
    PhotonTableWriter,
    read_photon_table,
)

h5py = pytest.importorskip("h5py")


def _events():
    channels = SpectralChannels.flat([500.0, 650.0, 800.0], [650.0, 800.0, 1100.0], [0, 0, 1])
    det = MKIDDetector(
        (3, 5), [650.0, 950.0], 1e-3, resolving_power=10.0, channels=channels,
        dark_count_rate_hz=2e4,
    )  # fmt: skip
    plist = det.photon_list(np.full((3, 3, 5), 40.0), np.random.default_rng(8), t0_s=2e-3)
    # The sample times of a 1 us read-out.
    plist["time_s"] = np.floor(plist["time_s"] * 1e6) * 1e-6
    return det, plist


def _write(path, det, plist):
    writer = PhotonTableWriter(
        path,
        {
            "sample_period_s": 1e-6,
            "band_edges_nm": det.band_edges_nm,
            "detector_shape": np.array(det.shape),
            "duration_s": 3e-3,
        },
    )
    half = plist.size // 2
    writer.write(plist[:half])
    writer.write(plist[half:])
    return writer.close()


def test_npz_and_hdf5_tables_hold_the_same_photons(tmp_path):
    det, plist = _events()
    npz = read_photon_table(_write(tmp_path / "p.npz", det, plist))
    h5 = read_photon_table(_write(tmp_path / "p.h5", det, plist))
    assert int(npz["format_version"]) == FORMAT_VERSION == 2
    for name, dtype in COLUMNS.items():
        assert npz[name].dtype == dtype
        np.testing.assert_array_equal(h5[name], npz[name])
    # True and measured wavelengths are two columns; dark counts have no true one.
    dark = np.isnan(npz["wavelength_nm"])
    assert 0 < dark.sum() < dark.size
    assert np.all(npz["measured_wavelength_nm"][~dark] != npz["wavelength_nm"][~dark])


def test_hdf5_table_follows_the_mkid_pipeline_layout(tmp_path):
    det, plist = _events()
    path = _write(tmp_path / "photons.h5", det, plist)
    ny, nx = det.shape
    with h5py.File(path, "r") as f:
        table = f["photons/photontable"]
        assert table.dtype == MKID_PIPELINE_DTYPE
        assert table.dtype.names == ("resID", "time", "wavelength", "weight")
        rows = table[()]
        beam = f["beammap/map"][()]
        assert beam.shape == (nx, ny) and f["beammap/flag"].shape == (nx, ny)
    # resID of a photon is the beam map's entry at its pixel, time in whole us.
    np.testing.assert_array_equal(rows["resID"], beam[plist["x"], plist["y"]])
    np.testing.assert_array_equal(rows["time"], np.rint(plist["time_s"] * 1e6).astype(np.uint32))
    np.testing.assert_allclose(rows["wavelength"], plist["measured_wavelength_nm"], rtol=1e-7)
    assert np.all(rows["weight"] == 1.0)
    assert np.all(np.diff(rows["time"].astype(np.int64)) >= 0)
