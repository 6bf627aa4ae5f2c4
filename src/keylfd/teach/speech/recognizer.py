"""Speech commands: the 11 phrases of Table 1 recognised with pocketsphinx, everything else rejected.

Grammar
-------
A JSGF grammar (:func:`grammar`) whose top rule is either one of the 11
command phrases or a **garbage loop**: one or more free phones (the 39 CMU
phones, each a pseudo-word ``ph_<phone>`` in the recogniser's dictionary).
A plain command grammar forces every utterance onto its nearest command
(the acoustic scores of non-commands overlap those of commands); with the
garbage alternative, speech that no command explains well is taken by the
phone loop instead and the utterance is rejected.  The trade-off is set by
the prior weight of the garbage branch (:data:`GARBAGE_WEIGHT`) together
with the word insertion penalty (:data:`WORD_PENALTY`, which each phone of
the loop pays while a command pays it once per word) and a low silence
probability (:data:`SILENCE_PROB`, so that silence cannot stand in for the
speech a phone loop would otherwise have to pay for).

Calibration (``benchmarks/teach_speech_rejection.py``): espeak-ng voices
en-us+m1, en-us+f2, en-gb-scotland, en-029, en-us-nyc+m5 at 140 and 160
words/min, the 11 commands and 24 non-command sentences; of the weights
1e-10 ... 1e-40 the largest (most rejecting) one keeping >= 95% of commands
exact was kept: 1e-30 (96% of commands exact, 85% of non-commands rejected;
1e-25: 93% / 91%).  Measured on other voices and other sentences in
``tests/test_teach_speech.py``.

Short utterances such as "start over" were still taken for "go here" or
"start here": a two-word command needs little acoustic evidence to beat the
phone loop.  The three two-word commands (:data:`SHORT_COMMANDS`), which mark
keyframes and so move a demonstration on, get a lower prior weight
(:data:`SHORT_COMMAND_WEIGHT`), calibrated the same way (the benchmark's
``--short-weights``; the smallest weight keeping >= 95 % of commands exact):
1 -> 96.4 % of commands exact, 78.2 % of non-commands rejected; 1e-15 -> 96.4 %
/ 83.6 %; 1e-18 -> 95.5 % / 84.3 % (kept); 1e-20 -> 94.5 % / 84.6 %; 1e-22 ->
93.6 % / 85.0 % (non-commands: the benchmark's sentences and the near misses
"start again", "go there", "and here", which the benchmark now has, and "start
over", which is left to the tests; the choice depends on the commands only).

The dictionary holds only the grammar's words, from the model's CMU
dictionary, except "experiment", said ``IH K S P EH R IH M AH N T`` or ``EH K
S ...`` (as espeak-ng and many speakers say it): with CMU's ``... R AH M
...`` the decoder failed to finish the phrase on several voices.
"""

from __future__ import annotations

import math
import os
import re
import tempfile
import time
from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np

from keylfd.errors import FormatError
from keylfd.teach.speech.audio import SAMPLE_RATE, read_wav
from keylfd.teach.phrases import TABLE1, Command, normalize

#: The CMU phone set of the en-us acoustic model (the garbage loop's alternatives).
PHONES = ("AA AE AH AO AW AY B CH D DH EH ER EY F G HH IH IY JH K L M N NG OW OY P R S SH T TH "
          "UH UW V W Y Z ZH").split()
#: Prior weight of the garbage branch relative to the command branch (calibrated, see module doc).
GARBAGE_WEIGHT = 1e-30
#: The two-word commands, which mark keyframes and move the session on: short, so other short speech
#: ("start over", "go there") matches them nearly as well as the phone loop does.
SHORT_COMMANDS = (Command.START, Command.GO, Command.END)
#: Their prior weight within the command branch (the others have 1): a stricter rejection for them.
SHORT_COMMAND_WEIGHT = 1e-18
#: Word insertion penalty (pocketsphinx ``wip``).
WORD_PENALTY = 1e-3
#: Silence insertion probability (pocketsphinx ``silprob``).
SILENCE_PROB = 1e-4
#: Decoder beams that decode espeak-ng and read speech well with this model.
BEAMS = {"beam": 1e-80, "wbeam": 1e-60, "pbeam": 1e-80}
#: Pronunciations used instead of the CMU dictionary's.
PRONUNCIATIONS = {"experiment": ("IH K S P EH R IH M AH N T", "EH K S P EH R IH M AH N T")}

_GARBAGE_PREFIX = "ph_"


def grammar(garbage_weight: float = GARBAGE_WEIGHT, short_weight: float = SHORT_COMMAND_WEIGHT) -> str:
    """The JSGF grammar: one of the 11 commands, or a phone loop that means "not a command".

    The commands of :data:`SHORT_COMMANDS` have the prior weight ``short_weight`` within the
    command branch, the others 1.
    """
    commands = " | ".join(f"/{short_weight if c in SHORT_COMMANDS else 1:g}/ "
                          f"( {' '.join(c.phrase.lower().split())} )" for c in TABLE1)
    phones = " | ".join(_GARBAGE_PREFIX + p.lower() for p in PHONES)
    return ("#JSGF V1.0;\ngrammar keylfd;\n"
            f"public <utterance> = /1/ <command> | /{garbage_weight:g}/ <garbage>;\n"
            f"<command> = {commands};\n"
            "<garbage> = <phone>+;\n"
            f"<phone> = {phones};\n")


def _model_dir() -> str:
    import pocketsphinx

    return os.path.join(pocketsphinx.get_model_path(), "en-us")


def _dictionary(cmudict: str) -> str:
    """Dictionary text: the grammar's words (all CMU pronunciations + extras) and the phone pseudo-words."""
    words = {w for c in TABLE1 for w in c.phrase.lower().split()}
    prons: dict[str, list[str]] = {}
    with open(cmudict, encoding="utf-8") as f:
        for line in f:
            parts = line.split()
            if parts and re.sub(r"\(\d+\)$", "", parts[0]) in words:
                prons.setdefault(re.sub(r"\(\d+\)$", "", parts[0]), []).append(" ".join(parts[1:]))
    prons.update({w: list(p) for w, p in PRONUNCIATIONS.items()})
    missing = words - set(prons)
    if missing:
        raise FormatError(f"{cmudict}: no pronunciation for {', '.join(sorted(missing))}")
    lines = [f"{w}{'' if i == 0 else f'({i + 1})'} {p}"
             for w, ps in sorted(prons.items()) for i, p in enumerate(ps)]
    lines += [f"{_GARBAGE_PREFIX}{p.lower()} {p}" for p in PHONES]
    return "\n".join(lines) + "\n"


@dataclass(frozen=True)
class Recognition:
    """What the recogniser heard in one utterance.

    Attributes
    ----------
    command : Command or None
        The recognised command, None when the utterance was rejected.
    hypothesis : str
        The decoder's best path (phone pseudo-words for rejected speech).
    score : float
        Best-path log score per 10 ms frame (natural log of the decoder's
        scaled likelihood; higher is better; comparable between utterances
        of one recogniser only).  The decoder keeps adaptive state from
        utterance to utterance, so the same audio scores slightly differently
        (about 1 %) after other utterances.
    duration : float
        Seconds of audio.
    decode_time : float
        Seconds the decoding took.
    """

    command: Command | None
    hypothesis: str
    score: float
    duration: float
    decode_time: float


class Recognizer:
    """A pocketsphinx decoder for the teaching commands, with garbage-loop rejection.

    Parameters
    ----------
    garbage_weight : float
        Prior weight of the "not a command" branch; larger rejects more.
    short_weight : float
        Prior weight of the two-word commands (:data:`SHORT_COMMANDS`) in the command branch;
        smaller rejects more short speech.
    """

    def __init__(self, garbage_weight: float = GARBAGE_WEIGHT, short_weight: float = SHORT_COMMAND_WEIGHT,
                 **decoder_options: object):
        try:
            import pocketsphinx
        except ImportError as err:  # pragma: no cover - the speech extra is missing
            raise FormatError("speech recognition needs the 'speech' extra "
                              "(pip install keylfd[speech])") from err
        self.garbage_weight, self.short_weight = garbage_weight, short_weight
        model = _model_dir()
        self._tmp = tempfile.TemporaryDirectory(prefix="keylfd-speech-")
        dict_path = os.path.join(self._tmp.name, "commands.dict")
        with open(dict_path, "w", encoding="utf-8") as f:
            f.write(_dictionary(os.path.join(model, "cmudict-en-us.dict")))
        self.decoder = pocketsphinx.Decoder(hmm=os.path.join(model, "en-us"), dict=dict_path, bestpath=False,
                                            wip=WORD_PENALTY, silprob=SILENCE_PROB, loglevel="FATAL",
                                            **{**BEAMS, **decoder_options})
        self.decoder.add_jsgf_string("commands", grammar(garbage_weight, short_weight))
        self.decoder.activate_search("commands")
        # pocketsphinx's FSG search sometimes ends without reaching the grammar's final state
        # ("Final result does not match the grammar") when it inserts silence / filler words
        # inside a phrase; such an utterance is decoded again without filler insertion.
        self._fallback = pocketsphinx.Decoder(hmm=os.path.join(model, "en-us"), dict=dict_path,
                                              bestpath=False, wip=WORD_PENALTY, silprob=SILENCE_PROB,
                                              loglevel="FATAL", fsgusefiller=False,
                                              **{**BEAMS, **decoder_options})
        self._fallback.add_jsgf_string("commands", grammar(garbage_weight, short_weight))
        self._fallback.activate_search("commands")

    def _result(self, n_samples: int, started: float, decoder: object = None) -> Recognition:
        decoder = decoder or self.decoder
        hyp = decoder.hyp()
        text = hyp.hypstr if hyp is not None else ""
        frames = max(decoder.n_frames(), 1)
        score = math.log(hyp.score) / frames if hyp is not None and hyp.score > 0 else -math.inf
        command = None
        if text and not any(w.startswith(_GARBAGE_PREFIX) for w in text.split()):
            key = normalize(text)
            command = next((c for c in TABLE1 if normalize(c.phrase) == key), None)
        return Recognition(command, text, score, n_samples / SAMPLE_RATE, time.perf_counter() - started)

    def decode(self, samples: np.ndarray) -> Recognition:
        """Decode one utterance: 16 kHz mono int16 samples, shape (n,)."""
        raw = np.ascontiguousarray(samples, dtype=np.int16).tobytes()
        started = time.perf_counter()
        for decoder in (self.decoder, self._fallback):
            decoder.start_utt()
            decoder.process_raw(raw, full_utt=True)
            decoder.end_utt()
            if decoder.hyp() is not None and decoder.hyp().hypstr:
                break
        return self._result(len(raw) // 2, started, decoder)

    def decode_file(self, path: str | os.PathLike) -> Recognition:
        """Decode a WAV file (converted to 16 kHz mono 16-bit if needed; FormatError if not PCM WAV)."""
        return self.decode(read_wav(path))

    def listen(self, device: int | str | None = None) -> Iterator[Recognition]:
        """Recognise utterances from a microphone (``sounddevice``), one per pause, forever.

        Utterances are cut by pocketsphinx's voice-activity endpointer.
        """
        import pocketsphinx
        import sounddevice

        ep = pocketsphinx.Endpointer(sample_rate=SAMPLE_RATE)
        n_frame = ep.frame_bytes // 2
        with sounddevice.RawInputStream(samplerate=SAMPLE_RATE, channels=1, dtype="int16",
                                        blocksize=n_frame, device=device) as stream:
            n, started = 0, 0.0
            while True:
                data, _overflow = stream.read(n_frame)
                prev = ep.in_speech
                speech = ep.process(bytes(data))
                if speech is None:
                    continue
                if not prev:
                    self.decoder.start_utt()
                    n, started = 0, time.perf_counter()
                self.decoder.process_raw(speech)
                n += len(speech) // 2
                if not ep.in_speech:
                    self.decoder.end_utt()
                    yield self._result(n, started)

    def close(self) -> None:
        self._tmp.cleanup()


__all__ = ["Recognizer", "Recognition", "grammar", "Command"]
