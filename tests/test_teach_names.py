"""Names a user types (teachers, skills): refused when unsafe, and printed safely from any store."""

from __future__ import annotations

import pytest
from _teach_fakes import FakeWorld

from keylfd.cli import main
from keylfd.errors import DataError
from keylfd.teach.names import MAX_NAME_LENGTH, check_name, printable
from keylfd.teach.session import Session
from keylfd.teach.store import Store

BAD = {"empty": "", "whitespace": " \t ", "overlong": "x" * (MAX_NAME_LENGTH + 1), "newline": "ann\nbob",
       "ansi": "ann\x1b[2J\x1b[31m", "bidi": "ann\u202eevil", "nul": "a\x00b"}


@pytest.mark.parametrize("name", list(BAD.values()), ids=list(BAD))
def test_bad_names_are_refused(name):
    with pytest.raises(DataError, match="--teacher: ") as err:
        check_name(name, "--teacher")
    message = str(err.value)
    assert "\n" not in message and "\x1b" not in message and "\x00" not in message
    with pytest.raises(DataError, match="teacher"):
        Session(FakeWorld(), FakeWorld(), Store(":memory:"), teacher=name)
    with pytest.raises(DataError, match="skill"):
        Session(FakeWorld(), FakeWorld(), Store(":memory:"), skills=("close_box", name))


@pytest.mark.parametrize("name", ["ann", "José María", "李", "o'brien-2", "x" * MAX_NAME_LENGTH])
def test_good_names_are_kept_as_they_are(name):
    assert check_name(name, "--teacher") == name


@pytest.mark.parametrize("name", list(BAD.values()), ids=list(BAD))
def test_teach_refuses_a_bad_teacher_before_writing_anything(tmp_path, capsys, name):
    db = tmp_path / "s.sqlite"
    script = tmp_path / "s.txt"
    script.write_text("let's begin the experiment\n")
    assert main(["teach", "--teacher", name, "--db", str(db), "--script", str(script), "--no-speak"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("keylfd teach: error: --teacher: ") and "\x1b" not in err
    assert not db.exists()


def test_printable_escapes_control_characters_only():
    assert printable("José\n\x1b[31m\u202e") == "José\\n\\x1b[31m\\u202e"
    assert printable("x" * 100, limit=10) == "x" * 9 + "…"


def test_sessions_list_prints_names_of_an_older_store_safely(tmp_path, capsys):
    # A store written before names were checked: the Store itself takes any text.
    db = tmp_path / "old.sqlite"
    evil = "ann\n   9  forged row\x1b]0;title\x07\x1b[2J"
    with Store(db) as store:
        sid = store.begin_session(evil)
        store.start_demo(sid, evil, "close\x1b[31m_box", "kinesthetic")
        store.start_demo(sid, "y" * 10_000, "pour", "kinesthetic")
    assert main(["sessions", "list", str(db)]) == 0
    out = capsys.readouterr().out
    lines = out.splitlines()
    assert len(lines) == 3  # header + one line per demonstration: no forged row
    assert not any(ch in out for ch in "\x1b\x07")
    assert "ann\\n   9  forged row\\x1b]0;title\\x07\\x1b[2J" in lines[1] and "close\\x1b[31m_box" in lines[1]
    assert len(lines[2]) < 200 and "…" in lines[2]  # an overlong name is cut
