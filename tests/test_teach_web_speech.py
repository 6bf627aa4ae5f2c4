"""Push-to-talk of the web UI, with the microphone replaced by a recording (no sound card in CI)."""

import shutil
import subprocess
import sys
import types

import numpy as np
import pytest

from keylfd.teach.web import speech as web_speech


def _spoken(tmp_path, text):
    if not (shutil.which("espeak-ng") and shutil.which("sox")):
        pytest.skip(reason="espeak-ng and sox make the test audio; install them (make test does)")
    raw, wav = tmp_path / "raw.wav", tmp_path / "cmd.wav"
    subprocess.run(["espeak-ng", "-v", "en-us", "-s", "150", "-w", str(raw), text], check=True)
    subprocess.run(["sox", str(raw), "-r", "16000", "-c", "1", "-b", "16", str(wav)], check=True)
    from keylfd.teach.speech.audio import read_wav

    return read_wav(wav)


def _fake_sounddevice(samples, has_input=True):
    mod = types.ModuleType("sounddevice")

    def query_devices(kind=None):
        if not has_input:
            raise ValueError("No input device matching ''")
        return {"name": "fake microphone", "max_input_channels": 1}

    def rec(frames, samplerate, channels, dtype):
        assert samplerate == 16000 and channels == 1 and dtype == "int16"
        out = np.zeros((frames, 1), np.int16)
        n = min(frames, len(samples))
        out[:n, 0] = samples[:n]
        return out

    mod.query_devices, mod.rec, mod.wait = query_devices, rec, lambda: None
    return mod


def test_microphone_detection(monkeypatch):
    monkeypatch.setitem(sys.modules, "sounddevice", _fake_sounddevice(np.zeros(10, np.int16), has_input=True))
    assert web_speech.microphone_available()
    monkeypatch.setitem(sys.modules, "sounddevice",
                        _fake_sounddevice(np.zeros(10, np.int16), has_input=False))
    assert not web_speech.microphone_available()


def test_push_to_talk_recognises_and_rejects(tmp_path, monkeypatch):
    pytest.importorskip("pocketsphinx", reason="speech recognition is the `speech` extra")
    speech = web_speech.UploadedSpeech()
    try:
        command = _spoken(tmp_path, "release your arm")
        monkeypatch.setitem(sys.modules, "sounddevice", _fake_sounddevice(command))
        assert speech.record(seconds=len(command) / 16000 + 0.5) == "release your arm"
        other = _spoken(tmp_path, "the weather is lovely today")
        monkeypatch.setitem(sys.modules, "sounddevice", _fake_sounddevice(other))
        assert speech.record(seconds=len(other) / 16000 + 0.5) is None
    finally:
        speech.close()
