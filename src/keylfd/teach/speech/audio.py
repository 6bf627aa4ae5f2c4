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


#: Leading bytes of formats people record speech in, and their names.
_MAGIC = ((b"ID3", "an MP3 file"), (b"\xff\xfb", "an MP3 file"), (b"\xff\xf3", "an MP3 file"),
          (b"OggS", "an Ogg (Vorbis/Opus) file"), (b"fLaC", "a FLAC file"),
          (b"\x1aE\xdf\xa3", "a WebM/Matroska file"),
          (b"FORM", "an AIFF file"), (b"#!AMR", "an AMR file"))


def _describe(path: str, err: BaseException) -> str:
    """What the file that is no PCM WAV looks like, from its first bytes (and the wave module's complaint)."""
    try:
        with open(path, "rb") as f:
            head = f.read(64)
    except OSError:
        head = b""
    if not head:
        return "the file is empty"
    if head[:4] == b"RIFF" and head[8:12] == b"WAVE":
        if "unknown format" in str(err):
            return f"a WAV file of {err} (compressed or floating-point samples, not PCM)"
        return f"a WAV file, but {err}" if str(err) else "a WAV file cut short"
    for magic, name in _MAGIC:
        if head.startswith(magic):
            return name
    if head[4:8] == b"ftyp":
        return "an MP4/M4A file"
    text = head.decode("utf-8", errors="replace")
    if "\ufffd" not in text[:-3] and all(c.isprintable() or c in "\t\r\n\ufffd" for c in text):
        return "a text file"  # (the last 3 bytes may be a character cut at byte 64)
    return f"unknown binary data starting with {head[:8].hex(' ')}"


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
        raise FormatError(f"{path}: not a PCM WAV file: {_describe(path, err)}; expected a RIFF/WAVE file of "
                          "8/16/24/32-bit PCM samples (e.g. ffmpeg -i IN -ac 1 -ar 16000 OUT.wav)") from None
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
