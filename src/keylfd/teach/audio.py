"""Reading speech audio for the recogniser: any PCM WAV becomes 16 kHz mono 16-bit samples.

The acoustic model expects 16 kHz mono 16-bit PCM.  Other PCM WAVs (8/16/24/32-bit,
any rate, any channel count) are converted: channels averaged, resampled with a
polyphase filter (:func:`scipy.signal.resample_poly`).  Anything else (not a WAV,
compressed WAV, empty) is a :class:`~keylfd.errors.FormatError`.
"""

from __future__ import annotations

import math
import os
import wave

import numpy as np
from scipy.signal import resample_poly

from keylfd.errors import FormatError

SAMPLE_RATE = 16000


def _to_float(frames: bytes, width: int, path: str) -> np.ndarray:
    if width == 1:
        return (np.frombuffer(frames, dtype=np.uint8).astype(np.float64) - 128.0) / 128.0
    if width == 2:
        return np.frombuffer(frames, dtype="<i2").astype(np.float64) / 32768.0
    if width == 3:
        b = np.frombuffer(frames, dtype=np.uint8).reshape(-1, 3).astype(np.int32)
        v = b[:, 0] | (b[:, 1] << 8) | (b[:, 2] << 16)
        v = np.where(v >= 1 << 23, v - (1 << 24), v)
        return v.astype(np.float64) / float(1 << 23)
    if width == 4:
        return np.frombuffer(frames, dtype="<i4").astype(np.float64) / float(1 << 31)
    raise FormatError(f"{path}: {8 * width}-bit samples are not supported (expected 8/16/24/32-bit PCM)")


def read_wav(path: str | os.PathLike) -> np.ndarray:
    """Samples of a PCM WAV file as 16 kHz mono int16, shape (n,).

    Raises
    ------
    FormatError
        Not a (PCM) WAV file, or no samples.
    """
    path = str(path)
    try:
        with wave.open(path, "rb") as w:
            channels, width, rate, n = w.getnchannels(), w.getsampwidth(), w.getframerate(), w.getnframes()
            frames = w.readframes(n)
    except (wave.Error, EOFError) as err:
        raise FormatError(f"{path}: not a PCM WAV file ({err})") from None
    except OSError as err:
        raise FormatError(f"{path}: cannot read ({err.strerror or err})") from None
    if n == 0 or not frames:
        raise FormatError(f"{path}: no audio samples")
    if channels == 1 and width == 2 and rate == SAMPLE_RATE:
        return np.frombuffer(frames, dtype="<i2").astype(np.int16)
    x = _to_float(frames, width, path)
    x = x[: len(x) // channels * channels].reshape(-1, channels).mean(axis=1)
    if rate != SAMPLE_RATE:
        g = math.gcd(int(rate), SAMPLE_RATE)
        x = resample_poly(x, SAMPLE_RATE // g, int(rate) // g)
    return np.clip(np.round(x * 32768.0), -32768, 32767).astype(np.int16)
