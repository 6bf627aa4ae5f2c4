"""Spoken feedback with espeak-ng, when it is installed.

Speaking never blocks the session: each message starts an ``espeak-ng``
process and returns; a message still being spoken is cut off by the next one
so that feedback does not queue up behind a slow voice.
"""

from __future__ import annotations

import shutil
import subprocess


class Speaker:
    """Say feedback messages aloud.

    Parameters
    ----------
    enabled : bool
        False (e.g. in tests) makes :meth:`say` do nothing.
    voice, speed : str, int
        espeak-ng voice name and words per minute.
    """

    def __init__(self, enabled: bool = True, voice: str = "en-us", speed: int = 160):
        self.enabled = enabled
        self.voice = voice
        self.speed = speed
        self._exe = shutil.which("espeak-ng") if enabled else None
        self._proc: subprocess.Popen[bytes] | None = None

    @property
    def available(self) -> bool:
        return self._exe is not None

    def say(self, message: str) -> None:
        if self._exe is None or not message:
            return
        self.stop()
        try:
            self._proc = subprocess.Popen(
                [self._exe, "-v", self.voice, "-s", str(self.speed), message],
                stdin=subprocess.DEVNULL,
                stdout=subprocess.DEVNULL,
                stderr=subprocess.DEVNULL,
            )
        except OSError:
            # No audio device or a broken install: spoken feedback is a convenience only.
            self._exe = None

    def stop(self) -> None:
        if self._proc is not None and self._proc.poll() is None:
            self._proc.terminate()
            self._proc.wait(timeout=2)
        self._proc = None
