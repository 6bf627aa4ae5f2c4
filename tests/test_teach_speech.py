"""Speech commands: recognition of the 11 phrases and rejection of other speech, on espeak-ng audio.

The voices and sentences here differ from those the rejection weight was calibrated on
(see keylfd.teach.speech.recognizer and benchmarks/teach_speech_rejection.py).
"""

from __future__ import annotations

import itertools
import json
import shutil
import subprocess
import wave
from concurrent.futures import ThreadPoolExecutor

import numpy as np
import pytest

pytest.importorskip("pocketsphinx", reason="speech extra (pocketsphinx) not installed")
if not (shutil.which("espeak-ng") and shutil.which("sox")):
    pytest.skip(reason="espeak-ng and sox are needed to synthesise test speech", allow_module_level=True)

from keylfd.cli import main  # noqa: E402
from keylfd.errors import FormatError  # noqa: E402
from keylfd.teach.speech.audio import read_wav  # noqa: E402
from keylfd.teach.phrases import TABLE1  # noqa: E402
from keylfd.teach.speech.recognizer import Recognizer, grammar  # noqa: E402

VOICES = ("en-us", "en+m3", "en+f3", "en-gb")
SPEEDS = (130, 170)
NON_COMMANDS = (
    "go to the store", "hold the door", "start the car", "let's eat", "what time is it",
    "I like green apples", "the weather is nice today", "can you hear me", "turn on the lights",
    "please sit down", "open the window",
    "my hand hurts", "where is the kitchen", "we need more coffee", "the meeting starts at noon",
    "call me tomorrow", "this is a test", "do you want to dance", "the cat is sleeping", "read me a story",
    "let's go home", "release the hounds", "here we go again", "I will be back soon",
    # A false accept the issue found: heard as "go here", which would mark a keyframe.
    "start over")


def say(text: str, voice: str, speed: int, path, rate: int = 16000, channels: int = 1) -> None:
    raw = path.with_suffix(".raw.wav")
    subprocess.run(["espeak-ng", "-v", voice, "-s", str(speed), "-w", str(raw), text], check=True)
    subprocess.run(["sox", "-q", str(raw), "-r", str(rate), "-c", str(channels), "-b", "16", str(path)],
                   check=True, stderr=subprocess.DEVNULL)
    raw.unlink()


@pytest.fixture(scope="module")
def corpus(tmp_path_factory):
    d = tmp_path_factory.mktemp("speech")
    items, jobs = [], []
    for (voice, speed), (kind, texts) in itertools.product(
            itertools.product(VOICES, SPEEDS),
            (("cmd", [c.phrase for c in TABLE1]), ("non", NON_COMMANDS))):
        for i, text in enumerate(texts):
            path = d / f"{kind}_{i:02d}_{voice.replace('+', '_')}_{speed}.wav"
            jobs.append((text, voice, speed, path))
            items.append((path, text, kind == "cmd"))
    with ThreadPoolExecutor(max_workers=2) as pool:  # the synthesis runs in subprocesses
        list(pool.map(lambda job: say(*job), jobs))
    return items


@pytest.fixture(scope="module")
def recognizer():
    r = Recognizer()
    yield r
    r.close()


def test_grammar_lists_the_eleven_commands_and_a_garbage_loop():
    g = grammar()
    for c in TABLE1:
        assert f"( {c.phrase.lower()} )" in g
    assert "/1e-18/ ( go here )" in g and "/1/ ( close your hand )" in g
    assert "<garbage> = <phone>+;" in g and "ph_zh" in g


@pytest.mark.slow
def test_commands_recognised_and_other_speech_rejected(corpus, recognizer):
    results = [(text, is_cmd, recognizer.decode_file(path)) for path, text, is_cmd in corpus]
    commands = [(t, r) for t, c, r in results if c]
    others = [(t, r) for t, c, r in results if not c]
    exact = np.mean([r.command is not None and r.command.phrase == t for t, r in commands])
    rejected = np.mean([r.command is None for t, r in others])
    rtf = sum(r.decode_time for _, _, r in results) / sum(r.duration for _, _, r in results)
    print(f"\n{len(commands)} commands: {exact:.1%} exact; {len(others)} other sentences: {rejected:.1%} "
          f"rejected; decoding {rtf:.3f} x real time")
    print("missed commands:",
          [(t, r.hypothesis) for t, r in commands if r.command is None or r.command.phrase != t])
    assert exact >= 0.95, [(t, r.hypothesis) for t, r in commands
                           if r.command is None or r.command.phrase != t]
    assert rejected >= 0.80, [(t, r.hypothesis) for t, r in others if r.command is not None]
    # "start over" must not move a demonstration on (start / go / end here) in any voice.
    start_over = [r for t, r in others if t == "start over"]
    assert all(r.command is None or r.command.phrase not in ("start here", "go here", "end here")
               for r in start_over), [r.hypothesis for r in start_over]
    # Never a wrong command for a command: a miss is a rejection, not a substitution.
    assert sum(r.command is not None and r.command.phrase != t for t, r in commands) <= 1


def test_other_wav_formats_are_converted(tmp_path, recognizer):
    a = tmp_path / "a.wav"
    say("go here", "en-us", 150, a, rate=44100, channels=2)
    with wave.open(str(a)) as w:
        assert (w.getframerate(), w.getnchannels()) == (44100, 2)
    samples = read_wav(a)
    assert samples.dtype == np.int16 and abs(len(samples) / 16000 - w.getnframes() / 44100) < 0.01
    assert recognizer.decode_file(a).command.phrase == "go here"


def test_non_wav_is_a_format_error(tmp_path, capsys):
    bad = tmp_path / "notes.wav"
    bad.write_text("not audio")
    with pytest.raises(FormatError, match="not a PCM WAV"):
        read_wav(bad)
    assert main(["teach", "recognize", str(bad)]) == 2
    assert "not a PCM WAV" in capsys.readouterr().err


def test_recognize_cli_json(tmp_path, capsys):
    files = []
    for name, text in (("a", "start here"), ("b", "the cat is sleeping"), ("c", "close your hand")):
        files.append(tmp_path / f"{name}.wav")
        say(text, "en-us", 150, files[-1])
    assert main(["teach", "recognize", *map(str, files), "--json"]) == 0
    rows = [json.loads(line) for line in capsys.readouterr().out.splitlines()]
    assert [r["file"] for r in rows] == [str(f) for f in files]
    assert [r["command"] for r in rows] == ["start here", None, "close your hand"]
    assert all(isinstance(r["score"], float) for r in rows)
    assert main(["teach", "recognize", *map(str, files)]) == 0
    out = capsys.readouterr().out.splitlines()
    assert out[1].endswith("(rejected)") and out[0].endswith("start here")


def test_result_does_not_depend_on_what_was_decoded_before(tmp_path, recognizer):
    files = []
    for name, text, voice in (("a", "hold your arm", "en-us"), ("b", "turn on the lights", "en+f3"),
                              ("c", "open your hand", "en-gb")):
        files.append(tmp_path / f"{name}.wav")
        say(text, voice, 150, files[-1])
    first = recognizer.decode_file(files[0])
    for f in files[1:]:
        recognizer.decode_file(f)
    again = recognizer.decode_file(files[0])
    # pocketsphinx adapts a little from utterance to utterance: the result stays, the score moves slightly.
    assert again.hypothesis == first.hypothesis and again.score == pytest.approx(first.score, rel=0.05)
    assert first.command is not None and first.command.phrase == "hold your arm"
