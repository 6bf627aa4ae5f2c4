"""Calibrate the speech recogniser's garbage weight (keylfd.teach.speech.recognizer.GARBAGE_WEIGHT);
run by hand.

Synthesises the 11 commands and 27 non-command sentences with espeak-ng in the
calibration voices (other voices and sentences than tests/test_teach_speech.py),
decodes them with several garbage weights and prints, per weight, the fraction
of commands recognised exactly and of non-commands rejected, and the real-time
factor.  The kept weight is the largest (most rejecting) one with >= 95 %
of commands exact.

    .venv/bin/python benchmarks/teach_speech_rejection.py [--weights 1e-20,1e-25,1e-30,1e-40]
    .venv/bin/python benchmarks/teach_speech_rejection.py --weights 1e-30 --short-weights 1,1e-15,1e-18,1e-22

``--short-weights`` varies the prior weight of the two-word commands
(``keylfd.teach.speech.recognizer.SHORT_COMMAND_WEIGHT``) at each garbage weight; the kept one
is the smallest (most rejecting) with >= 95 % of commands exact.
"""

from __future__ import annotations

import argparse
import itertools
import subprocess
import tempfile
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

from keylfd.teach.phrases import TABLE1
from keylfd.teach.speech.recognizer import Recognizer

VOICES = ("en-us+m1", "en-us+f2", "en-gb-scotland", "en-029", "en-us-nyc+m5")
SPEEDS = (140, 160)
NON_COMMANDS = (
    "go back to bed", "hold on a second", "start the engine", "let's have lunch", "where are my keys",
    "the coffee is too hot", "can you help me", "close the door please", "open the box", "my arm is tired",
    "it is raining outside", "put it on the table", "I need a new phone", "we will see", "end of the story",
    "here it is", "watch out", "guide me home", "learn to swim", "begin again", "the dog is barking",
    "turn left at the corner", "what did you say", "thank you very much",
    # Near misses of the short commands (the tests' "start over" is not among them).
    "start again", "go there", "and here")


def synthesise(directory: Path) -> list[tuple[Path, str, bool]]:
    items, jobs = [], []
    for voice, speed in itertools.product(VOICES, SPEEDS):
        for kind, texts in (("cmd", [c.phrase for c in TABLE1]), ("non", NON_COMMANDS)):
            for i, text in enumerate(texts):
                path = directory / f"{kind}_{i:02d}_{voice.replace('+', '_')}_{speed}.wav"
                jobs.append((text, voice, speed, path))
                items.append((path, text, kind == "cmd"))

    def say(job: tuple[str, str, int, Path]) -> None:
        text, voice, speed, path = job
        raw = path.with_suffix(".raw.wav")
        subprocess.run(["espeak-ng", "-v", voice, "-s", str(speed), "-w", str(raw), text], check=True)
        subprocess.run(["sox", "-q", str(raw), "-r", "16000", "-c", "1", "-b", "16", str(path)], check=True,
                       stderr=subprocess.DEVNULL)

    with ThreadPoolExecutor(max_workers=2) as pool:
        list(pool.map(say, jobs))
    return items


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--weights", default="1e-10,1e-20,1e-25,1e-30,1e-40")
    p.add_argument("--short-weights", default="1e-18", help="prior weights of the two-word commands")
    args = p.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        items = synthesise(Path(tmp))
        print(f"{len(items)} utterances; voices {', '.join(VOICES)}; speeds {SPEEDS}")
        print(f"{'weight':>8}  {'short':>8}  {'commands exact':>14}  {'non-commands rejected':>21}  "
              f"{'x real time':>11}")
        for w, sw in itertools.product((float(x) for x in args.weights.split(",")),
                                       [float(x) for x in args.short_weights.split(",")]):
            rec = Recognizer(garbage_weight=w, short_weight=sw)
            res = [(text, is_cmd, rec.decode_file(path)) for path, text, is_cmd in items]
            rec.close()
            cmds = [(t, r) for t, c, r in res if c]
            non = [r for _, c, r in res if not c]
            exact = sum(r.command is not None and r.command.phrase == t for t, r in cmds) / len(cmds)
            rejected = sum(r.command is None for r in non) / len(non)
            rtf = sum(r.decode_time for *_, r in res) / sum(r.duration for *_, r in res)
            print(f"{w:>8g}  {sw:>8g}  {exact:>14.1%}  {rejected:>21.1%}  {rtf:>11.3f}")


if __name__ == "__main__":
    main()
