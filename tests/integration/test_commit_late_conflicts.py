"""The contract commit checks the committed volumes before taking the airspace lock, and under it only
what was written since (sequence numbers grow in commit order): a conflicting volume committed between
the two is still found and refuses the contract, on the real PostGIS."""

from __future__ import annotations

import pytest

from app.services.operations import contract_job
from app.services.operations.submit import submit_operation
from app.services.records.operations import Endpoint, Intent, OperationState, VolumeKind, VolumeRecord
from tests.scripted_sim import ScriptedSimulator
from tests.timeutil import at

pytestmark = pytest.mark.db


def _intent(o: str, d: str, t: float) -> Intent:
    return Intent(
        origin=Endpoint(vertiport=o),
        destination=Endpoint(vertiport=d),
        earliest_departure=t,
        latest_departure=t + 300,
        cruise_speed_mps=15.0,
        monte_carlo={"aircraft": 9, "seed": 1},
    )


def test_a_volume_committed_after_the_early_check_still_refuses_the_contract(container, monkeypatch):
    ctx = container.ctx
    t = at(hours=4)
    other = submit_operation(ctx, _intent("4", "5", t))
    mine = submit_operation(ctx, _intent("0", "2", t))
    assert other.state is OperationState.PLANNED and mine.state is OperationState.PLANNED
    original = contract_job.find_conflicts
    calls: list[tuple[int | None, list[str]]] = []

    def spy(uow, ctx_, op_id, contract, query=None, after_seq=None, foreign=True):
        found = original(uow, ctx_, op_id, contract, query, after_seq=after_seq, foreign=foreign)
        calls.append((after_seq, found))
        if after_seq is None and op_id == mine.id and len(calls) == 1:
            # between the early check and the lock: another operation commits a volume over our first OV
            ov = contract.ovs[0]
            frame = ctx_.view.base_airspace.frame
            rec = VolumeRecord(
                operation_id=other.id,
                kind=VolumeKind.CONTRACT,
                ordinal=999,
                footprint=frame.geometry_to_wgs84(ov.footprint),
                time_start=ov.time_start,
                time_end=ov.time_end,
                altitude_lower_m=ov.altitude_lower_m,
                altitude_upper_m=ov.altitude_upper_m,
            )
            with ctx_.locked() as w:
                w.volumes.add_many([rec], w.next_seq())
        return found

    monkeypatch.setattr(contract_job, "find_conflicts", spy)
    contract_job.generate_contract(ctx, ScriptedSimulator(), mine.id)
    early, late = calls[0], calls[1]
    assert early[0] is None and early[1] == []  # nothing met it before the lock
    assert late[0] is not None and late[1] == [str(other.id)]  # the late check, since `seen`, found it
    with ctx.uow() as uow:
        op = uow.operations.get(mine.id)
        assert op.replans >= 1 or op.state is OperationState.REJECTED  # that contract was not accepted


def test_a_constraint_added_after_the_early_proof_is_proven_against_under_the_lock(container, monkeypatch):
    """The contract is proven against the zones before the lock; a constraint stored between that
    proof and the lock changes the zones, so the proof is run again under the lock and refuses it.
    The constraint is stored without its propagation (which would also replace the route version, a
    second guard): the proof under the lock must not rely on it."""
    import time
    import uuid

    from app.domain.contracts.check import ViolationKind
    from app.services.operations import contract_commit
    from app.services.records.airspace import ConstraintRecord

    ctx = container.ctx
    mine = submit_operation(ctx, _intent("0", "2", at(hours=4)))
    assert mine.state is OperationState.PLANNED
    original_proof, original_prove = contract_commit.proof, contract_commit.prove
    locked_proofs: list[list] = []
    closures: list = []

    def spy_proof(uow, ctx_, op, contract, version, zones=None, corridor_obstacles=None):
        found = original_proof(uow, ctx_, op, contract, version, zones, corridor_obstacles)
        if zones is not None and not closures:  # the early proof: now a closure over the first OV
            ov = contract.ovs[0]
            area = ctx_.view.base_airspace.frame.geometry_to_wgs84(ov.footprint)
            with ctx_.locked(index=False) as w:
                rec = ConstraintRecord(
                    id=uuid.uuid4(),
                    name="closure",
                    owner="test",
                    polygon=area,
                    time_start=ov.time_start,
                    time_end=ov.time_end,
                    altitude_lower_m=None,
                    altitude_upper_m=None,
                    created_at=time.time(),
                    deleted_at=None,
                    seq=w.next_seq(),
                )
                w.constraints.add(rec)
            closures.append(rec)
        return found

    def spy_prove(uow, ctx_, op, contract, version):
        found = original_prove(uow, ctx_, op, contract, version)
        locked_proofs.append(found)
        return found

    monkeypatch.setattr(contract_commit, "proof", spy_proof)
    monkeypatch.setattr(contract_commit, "prove", spy_prove)
    contract_job.generate_contract(ctx, ScriptedSimulator(), mine.id)
    assert closures, "the early proof ran"
    assert locked_proofs and any(v.kind is ViolationKind.CONSTRAINT for v in locked_proofs[0])
    with ctx.uow() as uow:
        op = uow.operations.get(mine.id)
        contract = uow.volumes.of(mine.id, VolumeKind.CONTRACT)
    closure = closures[0].polygon
    if op.state is OperationState.ACCEPTED:  # only with a contract clear of the closure in time
        assert not any(
            v.footprint.intersects(closure)
            and v.time_start < closures[0].time_end
            and v.time_end > closures[0].time_start
            for v in contract
        )
