"""The one rule for names that become paths (viewer/names.py), on its own."""

from __future__ import annotations

import argparse

import pytest

from viewer.names import (
    FILE_NAME_MAX,
    FileName,
    InvalidNameError,
    SanitizedFileName,
    check_file_names,
    check_name,
    name_problem,
)


@pytest.mark.parametrize("name", ["mn", "multinet-2", "a.b_c", "x" * FILE_NAME_MAX, "0"])
def test_good_names(name: str) -> None:
    assert name_problem(name) is None and check_name(name) == name


@pytest.mark.parametrize(
    ("name", "reason"),
    [("", "empty"), ("a\x00", "NUL"), (".", "folder reference"), ("..", "folder reference"),
     ("a/b", "one path component"), ("a\\b", "one path component"),
     ("x" * (FILE_NAME_MAX + 1), f"at most {FILE_NAME_MAX}"), ("-x", "start with a letter"),
     (".x", "start with a letter"), ("a b", "may hold only"), ("é", "may hold only")],
)
def test_bad_names_say_why(name: str, reason: str) -> None:
    with pytest.raises(InvalidNameError, match=reason):
        check_name(name, "--name")


def test_a_long_name_is_not_echoed_whole() -> None:
    with pytest.raises(InvalidNameError) as e:
        check_name("x" * 100_000)
    assert len(str(e.value)) < 200


def test_sanitized_names_skip_only_the_character_rule() -> None:
    args = argparse.Namespace(name=SanitizedFileName("pwm car"))
    check_file_names(args)
    assert args.name == "pwm car" and type(args.name) is str
    with pytest.raises(InvalidNameError, match="one path component"):
        check_file_names(argparse.Namespace(name=SanitizedFileName("../x")))


def test_checked_names_travel_on_as_plain_str() -> None:
    args = argparse.Namespace(name=FileName("mn"), names=[FileName("a"), "b"], other=None)
    check_file_names(args)
    assert type(args.name) is str and [type(v) for v in args.names] == [str, str]
    with pytest.raises(InvalidNameError, match="--names"):
        check_file_names(argparse.Namespace(names=[FileName("ok"), FileName("..")]))
