"""One CLI convention, read from every verb's parser and its ``--help`` text: a description per verb,
every default shown, every duration in seconds with the unit in its name or help, ``--quiet`` with one
meaning."""

from __future__ import annotations

import argparse
import re
import subprocess
import sys

import pytest

from uav_twin.cli import VERBS, build_parser, shows_default
from uav_twin.commands.common import QUIET_HELP

#: an option that sets how long something lasts or waits, by its name
DURATION = re.compile(r"time(out|-limit)?\b|deadline|wall|delay|jitter|grace|duration|interval|-s$")
#: the unit said in its help: seconds
SECONDS = re.compile(r"\b(s|seconds?)\b")


def _verbs() -> dict[str, argparse.ArgumentParser]:
    parser = build_parser()
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    return dict(sub.choices)


def _options(p: argparse.ArgumentParser) -> list[argparse.Action]:
    return [a for a in p._actions if a.option_strings and not isinstance(a, argparse._HelpAction)]


def test_every_verb_is_registered_with_a_description() -> None:
    verbs = _verbs()
    assert set(verbs) == set(VERBS)
    missing = [v for v, p in verbs.items() if not (p.description or "").strip()]
    assert not missing, f"verbs without a description: {missing}"


@pytest.mark.parametrize("verb", VERBS)
def test_help_shows_every_default_and_seconds(verb: str) -> None:
    p = _verbs()[verb]
    text = p.format_help()
    for a in _options(p):
        flag = a.option_strings[-1]
        helptext = p._get_formatter()._expand_help(a) if a.help else ""
        if shows_default(a):
            assert "default" in helptext, f"{verb} {flag}: its default {a.default!r} is not shown"
        if DURATION.search(flag) and a.nargs != 0:
            assert SECONDS.search(helptext) or flag.endswith("-s"), f"{verb} {flag}: no unit (seconds)"
            assert not re.search(r"\bmin(utes?)?\b|\bms\b", helptext), f"{verb} {flag}: not in seconds"
    assert text.startswith("usage: uav-twin " + verb)


def test_quiet_means_one_thing_everywhere() -> None:
    helps = {
        verb: a.help for verb, p in _verbs().items() for a in _options(p) if "--quiet" in a.option_strings
    }
    assert len(helps) >= 5
    assert set(helps.values()) == {QUIET_HELP}, helps


def test_help_runs_as_a_command_for_every_verb() -> None:
    """``uav-twin VERB --help`` exits 0 with its usage (the same parser a user meets)."""
    for verb in ("run", "train", "evaluate"):
        r = subprocess.run(
            [sys.executable, "-m", "uav_twin", verb, "--help"], capture_output=True, text=True, timeout=120
        )
        assert r.returncode == 0, r.stderr
        assert r.stdout.startswith(f"usage: uav-twin {verb}")
        assert verb == "evaluate" or "(default: " in r.stdout
