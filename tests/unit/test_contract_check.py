"""The commit check (app.domain.contracts.check): honest contracts pass, each forced violation is found,
typed and explained; the contract assembly clips altitudes to the intent and ends with the corridor."""

from __future__ import annotations

import uuid
from dataclasses import replace

import numpy as np
import pytest
from shapely import affinity
from shapely.geometry import box

from app.domain.airspace import NoFlyZone
from app.domain.contracts.assembly import clip_altitude, trim_traces
from app.domain.contracts.check import (
    CommitFacts,
    ViolationKind,
    check_contract,
    corridor_span,
    summary,
)
from app.domain.contracts.simulation import Traces
from app.domain.planning import Planner, PlannerParams
from app.domain.volumes import Contract, OperationalVolume
from tests.timeutil import at
from tests.unit.planner_helpers import simple_airspace

BAND = (60.0, 120.0)


@pytest.fixture(scope="module")
def planned():
    """A planned W -> E route in a 4 x 4 km airspace with the service's windowed params, its corridor."""
    airspace = simple_airspace()
    params = PlannerParams(
        clearance_m=50.0,
        separation_m=54.0,
        speed_uncertainty_mps=1.0,
        along_track_tolerance_m=30.0,
        window_s=10.0,
        window_margin_s=2.0,
        arrival_tail_s=5.0,
    )
    planner = Planner(airspace, params)
    route = planner.plan((-1500.0, 0.0), (1500.0, 0.0), at(seconds=600), 15.0)
    return airspace, route, planner.corridor("op", route, BAND)


def honest(corridor) -> Contract:
    """One OV per corridor piece, 5 m inside it, with its time range, flown mid-band +- 5 m."""
    return Contract(
        tuple(
            OperationalVolume(
                time_start=p.time_start,
                time_end=p.time_end,
                footprint=p.footprint.buffer(-5.0),
                altitude_lower_m=85.0,
                altitude_upper_m=95.0,
            )
            for p in corridor
        )
    )


def facts(corridor, zones=(), band=BAND, simulated=3, stored=3) -> CommitFacts:
    return CommitFacts(corridor, list(zones), band, simulated, stored)


def kinds(violations) -> set[ViolationKind]:
    return {v.kind for v in violations}


def with_ov(contract: Contract, k: int, **changes) -> Contract:
    ovs = list(contract.ovs)
    ovs[k] = replace(ovs[k], **changes)
    return replace(contract, ovs=tuple(ovs))


def test_an_honest_contract_passes(planned):
    _, _, corridor = planned
    assert check_contract(honest(corridor), facts(corridor)) == []


def test_an_nfz_meeting_one_ov_is_found_with_the_shared_area(planned):
    _, _, corridor = planned
    contract = honest(corridor)
    ov = contract.ovs[10]
    c = ov.footprint.centroid
    zone = NoFlyZone("nfz-x", "school", box(c.x - 10, c.y - 10, c.x + 10, c.y + 10), box(0, 0, 1, 1))
    found = check_contract(contract, facts(corridor, [zone]))
    assert kinds(found) == {ViolationKind.NFZ}
    assert 10 in {v.ov for v in found}
    assert all(v.subject == "nfz-x" for v in found)
    assert max(v.amount or 0 for v in found) == pytest.approx(400.0, rel=1e-6)  # the whole 20 x 20 m zone
    assert "meets NFZ nfz-x" in found[0].message


def test_a_constraint_counts_only_while_active_and_in_the_altitude_band(planned):
    _, _, corridor = planned
    contract = honest(corridor)
    cid = uuid.uuid4()
    ov = contract.ovs[20]
    c = ov.footprint.centroid
    poly = box(c.x - 20, c.y - 200, c.x + 20, c.y + 200)

    def zone(t0, t1, lo=None, hi=None):
        return NoFlyZone(f"constraint-{cid}", "fire", poly, box(0, 0, 1, 1), lo, hi, t0, t1)

    active = check_contract(contract, facts(corridor, [zone(ov.time_start, ov.time_end)]))
    assert kinds(active) == {ViolationKind.CONSTRAINT}
    assert {v.subject for v in active} == {str(cid)}
    # over before the flight: nothing; above the OVs' band: nothing; touching in time only: nothing
    t0 = contract.time_start
    assert check_contract(contract, facts(corridor, [zone(t0 - 100, t0 - 50)])) == []
    assert check_contract(contract, facts(corridor, [zone(t0, t0 + 1e5, 100.0, 150.0)])) == []
    assert check_contract(contract, facts(corridor, [zone(t0 - 100, t0)])) == []


def test_an_ov_moved_sideways_is_outside_the_corridor_by_the_distance(planned):
    _, _, corridor = planned
    contract = honest(corridor)
    k = 15
    moved = with_ov(contract, k, footprint=affinity.translate(contract.ovs[k].footprint, 0.0, 25.0))
    found = check_contract(moved, facts(corridor))
    assert kinds(found) == {ViolationKind.CORRIDOR_SPACE}
    (v,) = found
    assert v.ov == k
    assert v.amount == pytest.approx(20.0, abs=1.0)  # 25 m moved, 5 m of slack
    assert f"OV {k} extends" in v.message


def test_an_ov_outlasting_the_corridor_is_outside_its_time_span(planned):
    """The gap of the issue: OVs run to the last Monte-Carlo sample, the corridor ends earlier."""
    _, _, corridor = planned
    contract = honest(corridor)
    last = len(contract.ovs) - 1
    late = with_ov(contract, last, time_end=contract.ovs[last].time_end + 6.0)
    found = check_contract(late, facts(corridor))
    assert kinds(found) == {ViolationKind.CORRIDOR_TIME}
    assert found[0].ov == last and found[0].amount == pytest.approx(6.0, abs=1e-6)
    assert "after the corridor" in found[0].message


def test_an_ov_spanning_two_pieces_is_not_covered_by_either(planned):
    """Containment in a union of pieces that each cover only part of the OV's time does not count."""
    _, _, corridor = planned
    contract = honest(corridor)
    k = 12
    wide = with_ov(contract, k, time_end=contract.ovs[k + 1].time_end)
    found = check_contract(wide, facts(corridor))
    assert kinds(found) == {ViolationKind.CORRIDOR_TIME}
    assert "spanned by no single corridor piece" in found[0].message


def test_altitude_bands_outside_the_intent_and_the_corridor(planned):
    """The gap of the issue: mid-band +- 5 m is outside a band narrower than 10 m."""
    _, _, corridor = planned
    contract = honest(corridor)
    narrow = (88.0, 92.0)
    found = check_contract(contract, facts(corridor, band=narrow))
    assert kinds(found) == {ViolationKind.INTENT_ALTITUDE}
    assert len(found) == len(contract.ovs)
    assert found[0].amount == pytest.approx(3.0)
    low = with_ov(contract, 3, altitude_lower_m=55.0)
    found = check_contract(low, facts(corridor))
    assert kinds(found) == {ViolationKind.INTENT_ALTITUDE, ViolationKind.CORRIDOR_ALTITUDE}
    assert {v.ov for v in found} == {3}


def test_a_contract_of_a_replaced_route_version_fails(planned):
    _, _, corridor = planned
    found = check_contract(honest(corridor), facts(corridor, simulated=3, stored=4))
    assert kinds(found) == {ViolationKind.ROUTE_VERSION}
    assert "route version 3" in found[0].message and "version 4" in found[0].message


def test_an_empty_contract_or_corridor_fails(planned):
    _, _, corridor = planned
    assert kinds(check_contract(Contract(()), facts(corridor))) == {ViolationKind.EMPTY}
    assert kinds(check_contract(honest(corridor), facts([]))) == {ViolationKind.CORRIDOR_TIME}


def test_every_violation_is_listed_and_summarised(planned):
    _, _, corridor = planned
    contract = honest(corridor)
    bad = with_ov(contract, 0, footprint=affinity.translate(contract.ovs[0].footprint, 0.0, 30.0))
    found = check_contract(bad, facts(corridor, band=(88.0, 92.0), simulated=1, stored=2))
    assert found[0].kind is ViolationKind.ROUTE_VERSION
    assert len(found) == 2 + len(contract.ovs)
    line = summary(found)
    assert line.count(";") == 2  # one part per kind: version, corridor, altitude
    assert f"(and {len(contract.ovs) - 1} more like it)" in line
    assert summary([]) == "no violations"
    assert corridor_span(corridor)[0] == corridor[0].time_start


def _traces(alts: np.ndarray) -> Traces:
    t = np.arange(len(alts), dtype=float)
    z = np.zeros((len(t), 2))
    return Traces(t, z, z, np.column_stack([alts, alts]), np.ones((len(t), 2), int), z + 15, t.astype(int))


def test_trim_traces_ends_at_the_given_time():
    tr = _traces(np.full(30, 90.0))
    cut = trim_traces(tr, 12.0)
    assert cut.t[-1] == 12.0 and cut.x.shape == (13, 2) and cut.chunk.shape == (13,)
    assert trim_traces(tr, 100.0) is tr
    assert len(trim_traces(tr, -5.0).t) == 2


def test_clip_altitude_keeps_samples_and_drops_only_margin():
    ov = OperationalVolume(0.0, 10.0, box(0, 0, 1, 1), 85.0, 95.0)  # samples at 90 +- 5 m margin
    strayed = OperationalVolume(10.0, 20.0, box(0, 0, 1, 1), 95.0, 105.0)  # samples at 100: outside
    clipped = clip_altitude(Contract((ov, strayed)), (88.0, 92.0), margin_m=5.0)
    assert (clipped.ovs[0].altitude_lower_m, clipped.ovs[0].altitude_upper_m) == (88.0, 92.0)
    assert clipped.ovs[1] == strayed  # left for the commit check to report
    wide = clip_altitude(Contract((ov,)), (60.0, 120.0), margin_m=5.0)
    assert wide.ovs[0] == ov


def test_the_footprint_margin_may_lie_outside_the_corridor_the_fleet_may_not(planned):
    _, _, corridor = planned
    contract = honest(corridor)
    k = 15
    out_by_7 = with_ov(contract, k, footprint=affinity.translate(contract.ovs[k].footprint, 0.0, 12.0))
    tight = check_contract(out_by_7, facts(corridor))  # 12 m moved, 5 m of slack: 7 m out
    assert kinds(tight) == {ViolationKind.CORRIDOR_SPACE}
    loose = check_contract(out_by_7, replace(facts(corridor), footprint_margin_m=8.0))
    assert loose == []
    still = check_contract(out_by_7, replace(facts(corridor), footprint_margin_m=3.0))
    assert kinds(still) == {ViolationKind.CORRIDOR_SPACE}
    assert "3-m footprint margin allowed" in still[0].message
