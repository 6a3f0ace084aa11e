"""The white-noise floor of a recorded channel: R for a log without ground truth.

A handling manoeuvre moves the signals below a few hertz; above the upper half of the band up to
the Nyquist frequency what a sensor reads is its noise and the vibration the model does not
describe (engine, road, wheel hop), which is what R is for. So the floor is the mean of the
channel's power spectral density (Welch, Hann windows of 2 s) over [f_s / 4, f_s / 2], read as
white noise over the whole band: sigma^2 = PSD * f_s / 2. Manoeuvres, offsets and slow drift
do not enter it, unlike the RMS of first differences.
"""
from __future__ import annotations

import numpy as np
from scipy.signal import welch

#: the lower edge of the band the floor is read from, as a fraction of the Nyquist frequency
BAND_START = 0.5
#: s: the Welch segment length
SEGMENT_S = 2.0


def noise_floor(y: np.ndarray, T: float) -> float:
    """1-sigma white noise of samples ``y`` taken every ``T`` (NaN where there are fewer than two
    segments of finite samples)."""
    y = np.asarray(y, dtype=float)
    y = y[np.isfinite(y)]
    nseg = int(round(SEGMENT_S / T))
    if len(y) < 2 * nseg:
        return float('nan')
    fs = 1.0 / T
    f, psd = welch(y - np.mean(y), fs=fs, nperseg=nseg, detrend='linear')
    band = f >= BAND_START * fs / 2
    return float(np.sqrt(np.mean(psd[band]) * fs / 2))
