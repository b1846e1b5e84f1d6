"""The one "did you mean" rule, on the names the docs and the error messages promise."""

from __future__ import annotations

import pytest

from fmu_falsifier.names import closest, did_you_mean, edit_distance

#: the steam condenser's variables (FMU order)
SC = ("P", "T", "F", "Pm", "d1", "d2", "der(P)", "der(T)", "Fs", "p", "Q", "V", "Mcw", "tau", "Cp", "R",
      "Tcw", "F0", "Pref")


@pytest.mark.parametrize("typed, known, meant", [
    ("speed", ["Pos", "Speed"], "Speed"),                   # another case
    ("Poss", ["Pos", "Ref", "Speed"], "Pos"),               # similar spelling
    ("sede", ["name", "seed", "grid"], "seed"),
    ("sa-gd", ["ur", "sa", "gd", "sa+gd"], "sa+gd"),
    ("x3", ["x1", "x2"], "x1"),                             # one edit on a short name
    ("v", ["w"], "w"),
    ("pres", SC, "p"),                                       # an abbreviation (docs/getting-started.md)
    ("fault_mod", ["fault_mode", "k"], "fault_mode"),
    ("PREF", SC, "Pref"),                                    # similar, ignoring case
    ("Tcv", SC, "Tcw"),
])
def test_suggestions(typed, known, meant):
    assert closest(typed, known) == meant
    assert did_you_mean(typed, known) == f" (did you mean {meant!r}?)"


def test_nothing_close_suggests_nothing():
    assert closest("zzz", ["Pos", "Ref", "Speed"]) is None
    assert did_you_mean("zz", ["ur", "sa", "gd"]) == ""
    assert closest("p", ["p"]) is None and closest("", ["a"]) is None


def test_edit_distance():
    assert edit_distance("kitten", "sitting") == 3 and edit_distance("", "ab") == 2 and edit_distance("a", "a") == 0
