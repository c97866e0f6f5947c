"""DonkeyCar tubs made by DonkeyCar's own writers, imported, compared with what was written."""

from __future__ import annotations

import numpy as np
import pytest

from multinet.modes import BehavioralMode as B
from multinet.modes import OperationMode as O
from multinet.runs import Run
from multinet.validate import validate
from viewer.cli import main


def _v2_kept(spec, session: int) -> list[int]:
    return [i for i in spec.TUB_V2_SESSIONS[session] if i not in spec.TUB_V2_DELETED]


def _driven(values: dict) -> tuple[float, float]:
    """What drove the car: the pilot's values where the pilot drove (as the tub recorded them)."""
    mode = values["user/mode"]
    angle = values["pilot/angle"] if mode != "user" and values.get("pilot/angle") is not None \
        else values["user/angle"]
    throttle = values["pilot/throttle"] if mode == "local" else values["user/throttle"]
    return angle, throttle


def test_tub_v2_sessions_become_separate_valid_runs(imported, fixture_spec) -> None:
    spec = fixture_spec
    for session, name in enumerate(("tub_v2_session0", "tub_v2_session1")):
        assert validate(imported[name]) == []
        with Run(imported[name]) as run:
            kept = _v2_kept(spec, session)
            assert len(run) == len(kept)  # deleted records left out, nothing interpolated
            t = np.array([spec.tub_v2_time(i) for i in kept])
            np.testing.assert_allclose(run.timestamps, t, atol=6e-4)  # stored to the ms
            assert run.frame_rate == pytest.approx(spec.TUB_HZ)


def test_tub_v2_controls_map_from_minus_one_one(imported, fixture_spec) -> None:
    spec = fixture_spec
    for session in (0, 1):
        kept = _v2_kept(spec, session)
        with Run(imported[f"tub_v2_session{session}"]) as run:
            driven = np.array([_driven(spec.tub_v2_record(i)) for i in kept])
            np.testing.assert_allclose(run.steer, (driven[:, 0] + 1) / 2, atol=1e-6)
            np.testing.assert_allclose(run.motor, (driven[:, 1] + 1) / 2, atol=1e-6)
    # the pilot's angle, not the idle joystick's 0, is what the car did in local_angle
    with Run(imported["tub_v2_session0"]) as run:
        k = _v2_kept(spec, 0).index(10)
        assert run.steer[k] == pytest.approx((spec.tub_v2_record(10)["pilot/angle"] + 1) / 2)
        assert run.steer[k] != pytest.approx(0.5)


def test_tub_v2_modes(imported, fixture_spec) -> None:
    spec = fixture_spec
    E, A, C = O.EXPERT, O.AUTONOMOUS, O.CORRECTIONAL
    op0 = {**{i: E for i in range(8)}, **{i: A for i in range(8, 16)},
           **{i: C for i in range(16, 19)}, **{i: A for i in range(19, 24)}}
    op1 = {**{i: E for i in range(24, 30)}, **{i: A for i in range(30, 40)},
           **{i: C for i in range(40, 42)}, **{i: A for i in range(42, 48)}}
    beh = {**{i: B.DIRECT for i in range(8)}, **{i: B.FURTIVE for i in range(8, 16)},
           **{i: B.FOLLOW for i in range(24, 36)}}
    for session, op in ((0, op0), (1, op1)):
        kept = _v2_kept(spec, session)
        with Run(imported[f"tub_v2_session{session}"]) as run:
            assert run.operation.tolist() == [op[i] for i in kept]
            assert run.behavioral.tolist() == [beh.get(i, B.DIRECT) for i in kept]


def test_tub_v2_frames_fill_both_sides_and_attrs_say_how(imported, fixture_spec) -> None:
    spec = fixture_spec
    kept = _v2_kept(spec, 1)
    with Run(imported["tub_v2_session1"]) as run:
        assert (run.height, run.width) == (94, 168)
        for k in (0, 7, len(run) - 1):
            left, right = run.frame(k, "left"), run.frame(k, "right")
            np.testing.assert_array_equal(left, right)
            mean = left.reshape(-1, 3).mean(axis=0)
            np.testing.assert_allclose(mean, spec.colour(kept[k]), atol=4)
        attrs = run.attrs
        assert attrs["stereo"] is False or attrs["stereo"] == 0
        assert "fills both" in attrs["stereo_from_mono"]
        assert "rows 15..104" in attrs["frame_fit"] and "168x94" in attrs["frame_fit"]
        assert attrs["import"]["tub_version"] == 2
        assert attrs["ingest"]["resize"]["left"]["from"] == [120, 160]


def test_tub_v1_excluded_left_out_and_pause_is_a_gap(imported, fixture_spec) -> None:
    spec = fixture_spec
    path = imported["tub_v1"]
    assert validate(path) == []
    kept = [n for n in range(spec.TUB_V1_COUNT) if n not in spec.TUB_V1_EXCLUDED_NTH]
    with Run(path) as run:
        assert len(run) == len(kept)
        # v1 stores whole milliseconds since the tub's start, truncated
        t = np.array([spec.tub_v1_time(n) for n in kept])
        np.testing.assert_allclose(run.timestamps, t, atol=1.5e-3)
        jumps = np.diff(run.timestamps)
        assert (jumps > 10).sum() == 1  # the 20 s pause kept as a jump, no frames invented
        values = [spec.tub_v1_record(n) for n in kept]
        np.testing.assert_allclose(run.steer, [(v["user/angle"] + 1) / 2 for v in values],
                                   atol=1e-6)
        np.testing.assert_allclose(run.motor, [(v["user/throttle"] + 1) / 2 for v in values],
                                   atol=1e-6)
        expected_beh = [B.FURTIVE if v["behavior/label"] else B.DIRECT for v in values]
        assert run.behavioral.tolist() == expected_beh
        E, A, C = O.EXPERT, O.AUTONOMOUS, O.CORRECTIONAL
        op = [E] * 6 + [A] * 5 + [C] * 2 + [A] * 2 + [E] * 15  # by n, the order written
        assert run.operation.tolist() == [op[n] for n in kept]
        assert run.attrs["import"]["tub_version"] == 1


def test_imported_runs_open_in_info(imported, capsys) -> None:
    assert main(["info", *map(str, imported.values())]) == 0
    out = capsys.readouterr().out
    assert "tub_v2_session0.h5" in out and "corrections 1" in out

