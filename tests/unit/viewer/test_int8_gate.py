"""The model card's engine: what the int8 gates say before, without and after a gate ran."""

from __future__ import annotations

import json

from multinet.checkpoints import list_models
from multinet.quantize import GateResult, GateTolerance, write_gate
from viewer.int8_gate import GATE_FILE, Engine, Int8Gates
from viewer.workspace import Workspace, sample_data_dir


def _info():
    return next(i for i in list_models(sample_data_dir() / "models") if i.kind == "multinet")


def test_the_engine_is_json_without_nan_or_infinity() -> None:
    gate = {"max_abs": float("nan"), "losses": {"direct": {"rel": float("inf"), "n": 3}}}
    body = json.dumps(Engine("fp32", "no moments", gate).public(), allow_nan=False)
    assert json.loads(body)["gate"] == {"max_abs": None, "losses": {"direct": {"rel": None,
                                                                                "n": 3}}}


def test_off_not_checked_and_a_cached_verdict(tmp_path) -> None:
    ws = Workspace.open(tmp_path / "ws")
    info = _info()
    assert Int8Gates(ws, enabled=False).peek(info, "s1").reason.startswith("int8 is off")
    gates = Int8Gates(ws)
    assert gates.peek(info, "s1").path == "fp32"
    assert "not checked yet" in gates.peek(info, "s1").reason
    failed = GateResult(False, "int8 is off, fp32 predicts: furtive's loss moved by 9%", 512,
                        256, 0.9, 0.05)
    write_gate(gates.folder(info.name, "s1") / GATE_FILE, failed)
    engine = gates.peek(info, "s1")
    assert (engine.path, engine.reason) == ("fp32", failed.reason)
    assert engine.gate["moments"] == 512
    assert gates.peek(info, "s2").gate is None  # another checkpoint stamp: not checked
    strict = Int8Gates(ws, tolerance=GateTolerance(max_abs=0.0))
    assert strict.folder(info.name, "s1") != gates.folder(info.name, "s1")  # its own verdict
