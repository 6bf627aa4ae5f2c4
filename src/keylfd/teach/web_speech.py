"""Spoken commands in the web UI: a WAV file uploaded from the page, recognised like the terminal's speech.

viser's page cannot record the browser's microphone, and the server's own
microphone (``Recognizer.listen`` with sounddevice) is the terminal front end's
business; so the page offers an upload button for a recorded utterance
instead.  The file is decoded by :class:`keylfd.teach.speech.Recognizer` (the
11 commands of Table 1 with garbage-loop rejection), loaded on first use.
"""

from __future__ import annotations

import os
import tempfile

from keylfd.errors import FormatError
from keylfd.teach.audio import read_wav


class UploadedSpeech:
    """Recognise the command spoken in uploaded WAV files (one Recognizer, made on first use)."""

    def __init__(self) -> None:
        self._recognizer = None

    def recognize(self, content: bytes, name: str = "upload.wav") -> str | None:
        """The command phrase spoken in a WAV file's bytes, or None if the utterance is rejected.

        Raises FormatError (naming ``name``) when the bytes are no PCM WAV.
        """
        from keylfd.teach.speech import Recognizer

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
        if self._recognizer is None:
            self._recognizer = Recognizer()
        heard = self._recognizer.decode(samples)
        return None if heard.command is None else heard.command.phrase

    def close(self) -> None:
        if self._recognizer is not None:
            self._recognizer.close()
            self._recognizer = None
