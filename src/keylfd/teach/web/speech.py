"""Spoken commands in the web UI: a WAV file uploaded from the page, or push-to-talk on the server's
microphone.

viser's page cannot record the browser's microphone, so the page offers an
upload button for a recorded utterance and, where the machine running keylfd
(the robot's) has a microphone, a push-to-talk button that records a few
seconds from it with sounddevice.  Both are decoded by
:class:`keylfd.teach.speech.recognizer.Recognizer` (the 11 commands of Table 1 with
garbage-loop rejection), loaded on first use.
"""

from __future__ import annotations

import os
import tempfile

import numpy as np

from keylfd.errors import FormatError
from keylfd.teach.speech.audio import SAMPLE_RATE, read_wav

#: Seconds one push-to-talk press records.
TALK_SECONDS = 3.0


def microphone_available() -> bool:
    """Whether sounddevice loads (PortAudio present) and lists an input device."""
    try:
        import sounddevice
    except (ImportError, OSError):
        return False
    try:
        sounddevice.query_devices(kind="input")
    except Exception:  # noqa: BLE001 - PortAudio reports "no device" in several ways
        return False
    return True


class UploadedSpeech:
    """Recognise the command spoken in uploaded WAV files (one Recognizer, made on first use)."""

    def __init__(self) -> None:
        self._recognizer = None

    def recognize(self, content: bytes, name: str = "upload.wav") -> str | None:
        """The command phrase spoken in a WAV file's bytes, or None if the utterance is rejected.

        Raises FormatError (naming ``name``) when the bytes are no PCM WAV.
        """
        fd, path = tempfile.mkstemp(prefix="keylfd-upload-", suffix=".wav")
        try:
            with os.fdopen(fd, "wb") as f:
                f.write(content)
            try:
                samples = read_wav(path)
            except FormatError as err:  # name the uploaded file, not the temporary one
                raise type(err)(str(err).replace(path, name)) from None
        finally:
            os.unlink(path)
        return self._decode(samples)

    def record(self, seconds: float = TALK_SECONDS) -> str | None:
        """Record ``seconds`` from the default microphone and return the command phrase heard, or None."""
        import sounddevice

        audio = sounddevice.rec(int(seconds * SAMPLE_RATE), samplerate=SAMPLE_RATE, channels=1, dtype="int16")
        sounddevice.wait()
        return self._decode(np.asarray(audio).reshape(-1))

    def _decode(self, samples: np.ndarray) -> str | None:
        from keylfd.teach.speech.recognizer import Recognizer

        if self._recognizer is None:
            self._recognizer = Recognizer()
        heard = self._recognizer.decode(samples)
        return None if heard.command is None else heard.command.phrase

    def close(self) -> None:
        if self._recognizer is not None:
            self._recognizer.close()
            self._recognizer = None
