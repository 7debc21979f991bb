"""The photon table: every detected photon of a run in one file (NPZ or HDF5), in chunks.

Columns (one entry per detected event, in time order):

==========================  ========  ================================================
``time_s``                  float64   arrival time [s] from the start of the run, a
                                      multiple of ``sample_period_s`` (its read-out
                                      sample)
``x``, ``y``                int16     detector pixel (column, row) [px]
``band``                    int8      measured band (bin) index, from the measured
                                      wavelength
``wavelength_nm``           float32   the photon's true wavelength [nm] (NaN: a dark
                                      or hot-pixel event, no photon)
``measured_wavelength_nm``  float32   what the MKID measured [nm] (``inf``: measured
                                      E <= 0; false events: their bin's centre)
==========================  ========  ================================================

Format version 2 (version 1 had one ``wavelength_nm`` column, the *measured* one).
Metadata arrays: ``sample_period_s``, ``dead_time_s``, ``band_centres_nm``,
``band_edges_nm``, ``detector_shape`` (ny, nx), ``modulation_period_s``,
``n_substeps``, ``duration_s`` (simulated time) and ``format_version``.

A path ending in ``.h5`` or ``.hdf5`` writes HDF5 (needs the optional ``h5py``,
``pip install -e ".[hdf5]"``) in the layout of the MKID community's pipeline
(MKIDPipeline's ``Photontable``): ``/photons/photontable``, a compound table with
``resID`` (uint32: ``y * nx + x``), ``time`` (uint32, microseconds from the start),
``wavelength`` (float32, the *measured* wavelength in nm, as the pipeline stores the
calibrated one) and ``weight`` (float32, 1: no flat or spectral calibration), sorted by
time; ``/beammap/map`` (``(nx, ny)`` uint32 resID of each pixel, indexed ``[x, y]`` as
the pipeline's beam image) and ``/beammap/flag`` (all 0: no flags). What the pipeline
has no column for sits in ``/soapy_pwfs``: ``time_s``, ``true_wavelength_nm``,
``band``, and the metadata above as datasets. Pipeline tools can read the photon list
as they read an instrument's; the simulation's truth (true wavelengths) stays beside it.

Columns are spooled to temporary files while the run goes on and copied into the
file at the end in blocks, so memory stays bounded however long the run.
"""

from __future__ import annotations

import os
import tempfile
import zipfile
from pathlib import Path

import numpy as np

#: Column name -> on-disk dtype of the photon table.
COLUMNS: dict[str, np.dtype] = {
    "time_s": np.dtype(np.float64),
    "x": np.dtype(np.int16),
    "y": np.dtype(np.int16),
    "band": np.dtype(np.int8),
    "wavelength_nm": np.dtype(np.float32),
    "measured_wavelength_nm": np.dtype(np.float32),
}

FORMAT_VERSION = 2
#: File suffixes written as HDF5 (everything else: NPZ).
HDF5_SUFFIXES = (".h5", ".hdf5")
#: Row layout of MKIDPipeline's photon table (``Photontable.PhotonDescription``).
MKID_PIPELINE_DTYPE = np.dtype(
    [("resID", np.uint32), ("time", np.uint32), ("wavelength", np.float32), ("weight", np.float32)]
)
_COPY_BYTES = 1 << 22


class PhotonTableWriter:
    """Append photon events; :meth:`close` writes the NPZ or HDF5 file (atomic rename).

    Parameters
    ----------
    path : str or pathlib.Path
        Output ``.npz``, or ``.h5`` / ``.hdf5`` for the MKIDPipeline layout.
    metadata : dict
        Scalars or arrays stored beside the columns (see module docstring);
        ``detector_shape`` is needed for HDF5 (the resID and beam map).
    """

    def __init__(self, path: str | Path, metadata: dict) -> None:
        self.path = Path(path)
        self.metadata = {k: np.asarray(v) for k, v in metadata.items()}
        self.hdf5 = self.path.suffix.lower() in HDF5_SUFFIXES
        if self.hdf5:
            _require_h5py()
            if "detector_shape" not in self.metadata:
                raise ValueError("an HDF5 photon table needs metadata['detector_shape'] (ny, nx)")
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._dir = tempfile.TemporaryDirectory(prefix=".photons_", dir=self.path.parent)
        self._spools = {name: open(Path(self._dir.name) / f"{name}.bin", "wb") for name in COLUMNS}
        self.n_events = 0

    def write(self, events: np.ndarray) -> None:
        """Append a time-sorted chunk of events (fields of ``photon_list.PHOTON_DTYPE``)."""
        for name, dtype in COLUMNS.items():
            self._spools[name].write(np.ascontiguousarray(events[name], dtype=dtype).tobytes())
        self.n_events += len(events)

    def close(self) -> Path:
        """Write the file and remove the spool; returns its path."""
        for handle in self._spools.values():
            handle.close()
        tmp = self.path.with_name(f".{self.path.name}.{os.getpid()}.tmp")
        if self.hdf5:
            self._write_hdf5(tmp)
        else:
            self._write_npz(tmp)
        tmp.replace(self.path)
        self._dir.cleanup()
        return self.path

    def _spool(self, name: str) -> Path:
        return Path(self._dir.name) / f"{name}.bin"

    def _blocks(self, name: str):
        """(start, array) blocks of one spooled column."""
        dtype = COLUMNS[name]
        step = max(1, _COPY_BYTES // dtype.itemsize)
        with open(self._spool(name), "rb") as spool:
            start = 0
            while block := spool.read(step * dtype.itemsize):
                values = np.frombuffer(block, dtype=dtype)
                yield start, values
                start += values.size

    def _write_npz(self, tmp: Path) -> None:
        with zipfile.ZipFile(tmp, "w", compression=zipfile.ZIP_STORED, allowZip64=True) as zf:
            for name, dtype in COLUMNS.items():
                with zf.open(f"{name}.npy", "w", force_zip64=True) as out:
                    header = {"descr": np.lib.format.dtype_to_descr(dtype)}
                    header |= {"fortran_order": False, "shape": (self.n_events,)}
                    np.lib.format.write_array_header_2_0(out, header)
                    with open(self._spool(name), "rb") as spool:
                        while block := spool.read(_COPY_BYTES):
                            out.write(block)
            meta = self.metadata | {"format_version": np.asarray(FORMAT_VERSION)}
            for name, value in meta.items():
                with zf.open(f"{name}.npy", "w") as out:
                    np.lib.format.write_array(out, value, allow_pickle=False)

    def _write_hdf5(self, tmp: Path) -> None:
        import h5py

        ny, nx = (int(v) for v in self.metadata["detector_shape"])
        n = self.n_events
        with h5py.File(tmp, "w") as f:
            table = f.create_dataset(
                "photons/photontable", shape=(n,), dtype=MKID_PIPELINE_DTYPE, chunks=n > 0 or None
            )
            # PyTables' marks, so the pipeline's reader opens the dataset as a Table.
            table.attrs["CLASS"] = np.bytes_("TABLE")
            table.attrs["VERSION"] = np.bytes_("2.7")
            table.attrs["TITLE"] = np.bytes_("soapy_pwfs photon list")
            for i, field in enumerate(MKID_PIPELINE_DTYPE.names):
                table.attrs[f"FIELD_{i}_NAME"] = np.bytes_(field)
            extra = f.create_group("soapy_pwfs")
            for name, key in (
                ("time_s", "time_s"),
                ("wavelength_nm", "true_wavelength_nm"),
                ("band", "band"),
            ):
                data = extra.create_dataset(key, shape=(n,), dtype=COLUMNS[name])
                for start, values in self._blocks(name):
                    data[start : start + values.size] = values
            self._write_pipeline_rows(table, nx)
            beam = (np.arange(ny)[None, :] * nx + np.arange(nx)[:, None]).astype(np.uint32)
            f.create_dataset("beammap/map", data=beam)
            f.create_dataset("beammap/flag", data=np.zeros((nx, ny), dtype=np.uint32))
            for name, value in (self.metadata | {"format_version": FORMAT_VERSION}).items():
                extra.create_dataset(name, data=np.asarray(value))
            f.attrs["EXPTIME"] = float(self.metadata.get("duration_s", np.nan))
            f.attrs["creator"] = np.bytes_("soapy_pwfs")

    def _write_pipeline_rows(self, table, nx: int) -> None:
        """Fill the pipeline's table from the spooled columns, in blocks of events."""
        step = max(1, _COPY_BYTES // 8)
        for start in range(0, self.n_events, step):
            count = min(step, self.n_events - start)
            cols = {
                name: np.fromfile(
                    self._spool(name),
                    dtype=COLUMNS[name],
                    count=count,
                    offset=start * COLUMNS[name].itemsize,
                )
                for name in ("x", "y", "measured_wavelength_nm", "time_s")
            }
            table[start : start + count] = _pipeline_rows(
                cols["x"], cols["y"], cols["measured_wavelength_nm"], cols["time_s"], nx
            )


def _pipeline_rows(
    x: np.ndarray, y: np.ndarray, wavelength: np.ndarray, time_s: np.ndarray, nx: int
) -> np.ndarray:
    n = min(x.size, y.size, wavelength.size, time_s.size)
    rows = np.empty(n, dtype=MKID_PIPELINE_DTYPE)
    rows["resID"] = y[:n].astype(np.uint32) * nx + x[:n].astype(np.uint32)
    ticks = np.rint(time_s[:n] * 1e6)
    if ticks.size and ticks.max() >= 2**32:
        raise ValueError(
            "the MKIDPipeline time column (uint32 microseconds) holds runs up to 71.5 "
            "minutes; write an .npz photon table instead"
        )
    rows["time"] = ticks.astype(np.uint32)
    rows["wavelength"] = wavelength[:n]
    rows["weight"] = 1.0
    return rows


def _require_h5py() -> None:
    try:
        import h5py  # noqa: F401
    except ImportError:
        raise ImportError(
            "an .h5 photon table needs h5py: pip install -e '.[hdf5]' (or write .npz)"
        ) from None


def read_photon_table(path: str | Path) -> dict[str, np.ndarray]:
    """All columns and metadata of a photon table (NPZ or HDF5), read into memory.

    An HDF5 table is returned with the NPZ column names (``x``, ``y`` from the resID,
    ``measured_wavelength_nm`` from the pipeline's ``wavelength``) plus the pipeline
    columns under their own names.
    """
    path = Path(path)
    if path.suffix.lower() not in HDF5_SUFFIXES:
        with np.load(path, allow_pickle=False) as data:
            return {name: data[name] for name in data.files}
    _require_h5py()
    import h5py

    with h5py.File(path, "r") as f:
        table = f["photons/photontable"][()]
        out = {name: f["soapy_pwfs"][name][()] for name in f["soapy_pwfs"]}
        nx = int(out["detector_shape"][1])
        out |= {name: table[name] for name in MKID_PIPELINE_DTYPE.names}
        out["x"] = (table["resID"] % nx).astype(COLUMNS["x"])
        out["y"] = (table["resID"] // nx).astype(COLUMNS["y"])
        out["wavelength_nm"] = out.pop("true_wavelength_nm")
        out["measured_wavelength_nm"] = table["wavelength"]
        out["beammap"] = f["beammap/map"][()]
    return out
