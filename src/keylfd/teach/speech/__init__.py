"""Spoken commands and spoken feedback.

:mod:`.audio` reads and converts WAV audio (16 kHz mono 16-bit); :mod:`.recognizer` recognises one
of the 11 commands of Table 1 in it, or rejects the speech (pocketsphinx, the 'speech' extra);
:mod:`.voice` speaks the session's feedback (espeak-ng, when installed).  Importing this package
imports none of them.
"""
