"""Reading WAV files for the recogniser: a file that is no PCM WAV says what it is and what was expected."""

from __future__ import annotations

import wave

import numpy as np
import pytest

from keylfd.errors import FormatError
from keylfd.teach.speech.audio import read_wav


def _pcm(path, n=1600):
    with wave.open(str(path), "wb") as w:
        w.setnchannels(1)
        w.setsampwidth(2)
        w.setframerate(16000)
        w.writeframes(np.zeros(n, dtype="<i2").tobytes())


def _float_wav(path):
    _pcm(path)
    data = bytearray(path.read_bytes())
    data[20:22] = (3).to_bytes(2, "little")  # WAVE_FORMAT_IEEE_FLOAT
    path.write_bytes(bytes(data))


@pytest.mark.parametrize("make, what", [
    (lambda p: p.write_bytes(b""), "the file is empty"),
    (lambda p: p.write_text("start here\nthen go here\n"), "a text file"),
    (lambda p: p.write_bytes(b"ID3\x04\x00" + bytes(200)), "an MP3 file"),
    (lambda p: p.write_bytes(b"OggS" + bytes(200)), "an Ogg (Vorbis/Opus) file"),
    (lambda p: p.write_bytes(b"fLaC" + bytes(200)), "a FLAC file"),
    (lambda p: p.write_bytes(bytes(4) + b"ftypM4A " + bytes(200)), "an MP4/M4A file"),
    (_float_wav, "a WAV file of unknown format: 3 (compressed or floating-point samples, not PCM)"),
    (lambda p: p.write_bytes(bytes(range(200, 256))),
     "unknown binary data starting with c8 c9 ca cb cc cd ce cf"),
])
def test_a_file_that_is_no_pcm_wav_says_what_it_is(tmp_path, make, what):
    path = tmp_path / "speech.wav"
    make(path)
    with pytest.raises(FormatError) as err:
        read_wav(path)
    message = str(err.value)
    assert message.startswith(f"{path}: not a PCM WAV file: {what}; "
                              "expected a RIFF/WAVE file of 8/16/24/32-bit PCM")
    assert "()" not in message and "\n" not in message


def test_a_pcm_wav_is_read(tmp_path):
    path = tmp_path / "ok.wav"
    _pcm(path, 800)
    assert read_wav(path).shape == (800,)
