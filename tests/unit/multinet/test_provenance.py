"""Which runs a model's labels changed on: a relabelled run is named, a run that is not in
this workspace is not (a model trained elsewhere, as the shipped sample models are)."""

from __future__ import annotations

from multinet.provenance import changed_runs

RECORDED = {"runs": [{"run": "a", "run_id": "1", "digest": "x"},
                     {"run": "b", "run_id": "2", "digest": "y"},
                     {"run": "c", "run_id": "3", "digest": "z"}]}


def test_relabelled_runs_are_changed_and_absent_ones_are_not() -> None:
    assert changed_runs(RECORDED, {"1": "x", "2": "y-edited", "3": None}) == ["b"]
    assert changed_runs(RECORDED, {}) == []
    assert changed_runs(RECORDED, {"1": "x", "2": "y", "3": "z"}) == []
