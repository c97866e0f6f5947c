"""A model's colour for life (viewer/model_colours.py): chosen once, kept in models/colours.json,
never moved by a model added later; the book is untrusted data."""

from __future__ import annotations

import json
import threading
from pathlib import Path

from viewer.model_colours import BOOK, model_colours, read_book
from viewer.palette import MODELS, model_colors


def test_a_fresh_workspace_gets_the_palette_in_name_order_and_keeps_it(tmp_path: Path) -> None:
    names = ["multinet-sample", "mtl-sample"]
    first = model_colours(tmp_path, names)
    assert first == model_colors(names)  # as before for a workspace's first look
    book = json.loads((tmp_path / BOOK).read_text())
    assert book == {"version": 1, "colours": first}


def test_a_model_added_later_moves_no_other_colour(tmp_path: Path) -> None:
    before = model_colours(tmp_path, ["multinet-sample", "mtl-sample"])
    after = model_colours(tmp_path, ["a-quick", "multinet-sample", "mtl-sample"])
    assert {k: after[k] for k in before} == before  # sorted places moved; colours did not
    assert after["a-quick"] not in before.values()  # the first colour no model holds
    assert model_colors(after)["multinet-sample"] != before["multinet-sample"]  # the old rule


def test_a_removed_model_frees_its_colour_and_a_returning_one_gets_its_own(tmp_path: Path) -> None:
    first = model_colours(tmp_path, ["a", "b"])
    model_colours(tmp_path, ["b", "c"])  # a is gone: c takes the colour nobody present holds
    assert model_colours(tmp_path, ["a", "b", "c"])["a"] == first["a"]  # kept for life


def test_more_models_than_colours_share_the_least_held(tmp_path: Path) -> None:
    names = [f"m{i:02d}" for i in range(len(MODELS) + 2)]
    colours = model_colours(tmp_path, names)
    counts = sorted(list(colours.values()).count(c) for c in MODELS)
    assert counts[0] >= 1 and counts[-1] <= 2


def test_a_bad_book_is_read_as_untrusted(tmp_path: Path) -> None:
    (tmp_path / BOOK).write_text("{not json")
    assert read_book(tmp_path) == {}
    (tmp_path / BOOK).write_text(json.dumps({"colours": {"a": "#000000", "b": MODELS[2],
                                                         "": MODELS[1], "c": 3}}))
    assert read_book(tmp_path) == {"b": MODELS[2]}  # only palette colours of sane names
    assert model_colours(tmp_path, ["a", "b"]) == {"a": MODELS[0], "b": MODELS[2]}
    (tmp_path / BOOK).write_bytes(b" " * (2 << 20))
    assert read_book(tmp_path) == {}


def test_a_linked_book_is_neither_read_nor_written_through(tmp_path: Path) -> None:
    target = tmp_path / "elsewhere.json"
    target.write_text(json.dumps({"version": 1, "colours": {"a": MODELS[3]}}))
    models = tmp_path / "models"
    models.mkdir()
    (models / BOOK).symlink_to(target)
    assert model_colours(models, ["a", "b"]) == {"a": MODELS[0], "b": MODELS[1]}
    assert json.loads(target.read_text())["colours"] == {"a": MODELS[3]}


def test_threads_meeting_on_a_new_model_agree(tmp_path: Path) -> None:
    model_colours(tmp_path, ["x"])
    answers: list[dict[str, str]] = []
    threads = [threading.Thread(target=lambda: answers.append(model_colours(tmp_path, ["x", "y"])))
               for _ in range(8)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert all(a == answers[0] for a in answers) and answers[0]["x"] == MODELS[0]
