"""Science PSF and Strehl ratio at the imaging wavelength (1.65 um by default).

Strehl is the peak of the PSF divided by the peak of the perfect PSF computed on the
same sampling (``padding`` samples per lambda/D). The long-exposure Strehl is the peak
of the PSF averaged over the frames after burn-in. The Marechal estimate
``exp(-sigma^2)`` uses the piston-free residual RMS in radians at the same wavelength.
"""

from __future__ import annotations

import math

import numpy as np

from soapy_pwfs.errors import ParameterError
from soapy_pwfs.optics.fft import FFTBackend


class ScienceCamera:
    """Records residual OPDs and reports Strehl and residual RMS.

    Parameters
    ----------
    pupil : numpy.ndarray
        (n, n) pupil amplitude on the phase grid.
    wavelength_nm : float
        Imaging wavelength, nm (the paper: 1650).
    padding : int
        FFT samples per lambda/D (>= 2). 4 keeps the peak-sampling bias of a PSF
        centred between pixels below ~5 %.
    burn_in_frames : int
        Frames excluded from the long exposure.
    backend : FFTBackend, optional
        FFT plans (default double precision, so Strehl is exact to 1e-12).
    """

    def __init__(
        self,
        pupil: np.ndarray,
        wavelength_nm: float = 1650.0,
        padding: int = 4,
        burn_in_frames: int = 0,
        backend: FFTBackend | None = None,
    ) -> None:
        if not wavelength_nm > 0:
            raise ParameterError("wavelength_nm", f"must be > 0 (got {wavelength_nm})")
        if int(padding) < 2:
            raise ParameterError("padding", f"must be >= 2 for Nyquist sampling (got {padding})")
        self.pupil = np.asarray(pupil, dtype=float)
        self.wavelength_nm = float(wavelength_nm)
        self.padding = int(padding)
        self.burn_in_frames = int(burn_in_frames)
        self._inside = self.pupil > 0
        self._size = self.pupil.shape[0] * self.padding
        backend = backend if backend is not None else FFTBackend("double")
        # The pupil fills only the first n rows of the padded grid: transforming those
        # rows, then every column, is the 2-D FFT with 40 % fewer 1-D transforms.
        n = self.pupil.shape[0]
        self._field = backend.aligned_zeros((self._size, self._size))
        self._row_fft = backend.plan_on_array(self._field[:n], forward=True, axes=(-1,))
        self._column_fft = backend.plan_on_array(self._field, forward=True, axes=(-2,))
        self._intensity_buffer = np.empty(self._field.shape, dtype=self._field.real.dtype)
        self.perfect_psf = self.psf(np.zeros(self.pupil.shape))
        self._peak = float(self.perfect_psf.max())
        self.reset()

    def reset(self) -> None:
        """Forget recorded frames."""
        self.frames = 0
        # Kept in FFT order (zero frequency at [0, 0]); shifted to centred when read.
        self._long_exposure_fft_order = np.zeros((self._size, self._size))
        self.long_frames = 0
        self.strehl_history: list[float] = []
        self.rms_history: list[float] = []

    @property
    def long_exposure_sum(self) -> np.ndarray:
        """Sum of the PSFs after burn-in (unnormalised, centred)."""
        return np.fft.fftshift(self._long_exposure_fft_order)

    def _intensity(self, opd_nm: np.ndarray) -> np.ndarray:
        """Unnormalised PSF in FFT order, in the FFT's precision (a view reused per call)."""
        n = self.pupil.shape[0]
        field = self._field
        field[n:] = 0
        field[:n, n:] = 0
        field[:n, :n] = self.pupil * np.exp(2j * np.pi * np.asarray(opd_nm) / self.wavelength_nm)
        self._row_fft.execute()
        self._column_fft.execute()
        out = self._intensity_buffer
        np.multiply(field.real, field.real, out=out)
        out += field.imag**2
        return out

    def psf(self, opd_nm: np.ndarray) -> np.ndarray:
        """Unnormalised PSF (intensity), centred."""
        return np.fft.fftshift(self._intensity(opd_nm)).astype(float)

    def residual_rms_nm(self, opd_nm: np.ndarray) -> float:
        """Piston-free RMS of the OPD over the pupil, nm."""
        values = np.asarray(opd_nm)[self._inside]
        return float(np.std(values))

    def strehl(self, opd_nm: np.ndarray) -> float:
        """Instantaneous Strehl ratio of one OPD."""
        return float(self.psf(opd_nm).max() / self._peak)

    def marechal(self, rms_nm: float) -> float:
        """Marechal estimate exp(-sigma^2), sigma in rad at the science wavelength."""
        return math.exp(-((2.0 * math.pi * rms_nm / self.wavelength_nm) ** 2))

    def record(self, opd_nm: np.ndarray) -> float:
        """Add one residual frame; return its instantaneous Strehl."""
        # The peak and the sum do not depend on where the zero frequency sits: the
        # centring shift is paid once, when the long exposure is read.
        image = self._intensity(opd_nm)
        strehl = float(image.max()) / self._peak
        self.strehl_history.append(strehl)
        self.rms_history.append(self.residual_rms_nm(opd_nm))
        if self.frames >= self.burn_in_frames:
            self._long_exposure_fft_order += image
            self.long_frames += 1
        self.frames += 1
        return strehl

    @property
    def long_exposure_psf(self) -> np.ndarray:
        """Mean PSF after burn-in, normalised to the perfect peak (peak = Strehl)."""
        if self.long_frames == 0:
            return np.zeros_like(self._long_exposure_fft_order)
        return self.long_exposure_sum / self.long_frames / self._peak

    def strehl_of_sum(self, psf_sum: np.ndarray, frames: int) -> float:
        """Strehl of the mean of ``frames`` PSFs whose sum is ``psf_sum`` (any order:
        the peak does not depend on where the zero frequency sits); NaN for none."""
        if frames <= 0:
            return float("nan")
        return float(psf_sum.max()) / frames / self._peak

    @property
    def long_exposure_strehl(self) -> float:
        """Peak of the long-exposure PSF relative to the perfect one (NaN before data)."""
        if self.long_frames == 0:
            return float("nan")
        return float(self.long_exposure_psf.max())
