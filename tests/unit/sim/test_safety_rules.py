"""The safety driver's rules per behavioral mode (docs/CLOSED_LOOP.md, "Safety rules"): the
mode's own expert is (almost) never taken over, a car outside a mode's band is, and every
takeover ends by the same hand-back rule once the car is back in the band."""

from __future__ import annotations

import numpy as np
import pytest

from multinet.modes import BehavioralMode
from multinet.sim import World
from multinet.sim.drive import Episode
from multinet.sim.experts import Expert
from multinet.sim.policies import blind_drive
from multinet.sim.safety import MIN_CORRECTION_S, SafetyConfig
from multinet.trajectory import CarParams, speed_to_motor

ROUTES = [(k % 3, 23.0 + 41.0 * k) for k in range(8)]  # (world seed, start metres)


@pytest.fixture(scope="module")
def worlds() -> dict[int, World]:
    return {k: World.generate(k) for k in range(3)}


@pytest.mark.parametrize("mode", list(BehavioralMode), ids=lambda m: m.name.lower())
def test_the_modes_own_expert_scores_at_least_98_percent(worlds: dict, mode: BehavioralMode
                                                         ) -> None:
    scores = [blind_drive(worlds[w], mode, None, seconds=30, seed=k, start_s=s).autonomy
              for k, (w, s) in enumerate(ROUTES)]
    assert np.mean(scores) >= 98.0, scores


def _other_expert(mode: BehavioralMode, speed: float | None = None):  # noqa: ANN202
    """A driver that drives as another mode's expert (optionally at a fixed speed)."""
    experts: dict[int, Expert] = {}

    def command(ep: Episode) -> tuple[float, float]:
        e = experts.setdefault(id(ep), Expert(ep.world, mode, np.random.default_rng(7),
                                              car=ep.car, side=ep.expert.side))
        steer, motor = e.command(ep.vehicle, ep.lead)
        return steer, float(speed_to_motor(speed, ep.car)) if speed is not None else motor

    return command


def _reasons(worlds: dict, mode: BehavioralMode, command) -> list[str]:  # noqa: ANN001
    out = []
    for k, (w, s) in enumerate(ROUTES[:4]):
        out += [r for _, r in blind_drive(worlds[w], mode, command, seconds=30, seed=k,
                                          start_s=s).takeovers]
    return out


def test_furtive_takes_over_a_car_driving_the_centre_or_fast_along_the_edge(worlds: dict) -> None:
    centre = _reasons(worlds, BehavioralMode.FURTIVE, _other_expert(BehavioralMode.DIRECT))
    assert "far from the edge" in centre
    fast = _reasons(worlds, BehavioralMode.FURTIVE, _other_expert(BehavioralMode.FURTIVE, 2.3))
    assert "too fast near an edge" in fast


def test_follow_takes_over_a_car_that_falls_back_and_hands_back_soon(worlds: dict) -> None:
    """Too slow for the lead car: outside the gap band (or lost), then back within seconds."""
    slow = _other_expert(BehavioralMode.DIRECT, 0.6)
    drives = [blind_drive(worlds[w], BehavioralMode.FOLLOW, slow, seconds=30, seed=k, start_s=s)
              for k, (w, s) in enumerate(ROUTES[:4])]
    reasons = {r for d in drives for _, r in d.takeovers}
    assert reasons & {"gap above the follow band", "lost the lead car"}
    longest = max(c for d in drives for c in d.corrections_s())
    assert MIN_CORRECTION_S <= longest < 4.0  # the 9 s hand-back after a lost lead is gone


def test_the_hand_back_rule_is_the_same_in_every_mode(worlds: dict) -> None:
    """Whatever the mode, a correction ends on the first frame the car is back in the band."""
    for mode in BehavioralMode:
        ep = Episode(worlds[0], mode, seed=3, start_s=40.0, car=CarParams())
        ep.safety.correcting = True
        for _ in range(300):
            was = ep.safety.correcting
            now = ep.safety.update(0, ep.vehicle, ep.lead)
            if was and not now:
                assert ep.safety.in_band(ep.vehicle, ep.lead)
                break
            ep.advance(*ep.expert.command(ep.vehicle, ep.lead))
        else:
            pytest.fail(f"{mode.name}: the expert never got back in the band")


def test_safety_config_refuses_a_band_that_is_not_one() -> None:
    with pytest.raises(ValueError, match="follow_gap_min_m"):
        SafetyConfig(follow_gap_min_m=4.0, follow_gap_max_m=3.0)


def test_a_car_that_passed_the_lead_is_below_the_band_not_lost(worlds: dict) -> None:
    """The gap is signed: 1 m past the lead car is -1 m, not the rest of the loop."""
    ep = Episode(worlds[0], BehavioralMode.FOLLOW, seed=1, start_s=50.0, car=CarParams())
    ep.lead.s = 49.0
    assert ep.safety.follow_gap(ep.vehicle, ep.lead) == pytest.approx(-1.0, abs=0.05)
    assert ep.safety.outside_band(ep.vehicle, ep.lead) == ["gap below the follow band"]
    assert ep.safety.danger(ep.vehicle, ep.lead) != "lost the lead car"
