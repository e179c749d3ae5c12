"""What the verification reads from a running service: its published JSON, through the HTTP API."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from app.verification.model import ContractFlight, Snapshot, VerificationError, parse_time


def contract_volumes(feature_collection: Mapping[str, Any]) -> list[dict[str, Any]]:
    """``GET /operations/{id}/contract`` (GeoJSON OVs) -> F3548 Volume4D dicts, written out here."""
    out = []
    for f in feature_collection.get("features", []):
        p, g = f["properties"], f["geometry"]
        if g["type"] != "Polygon":
            raise VerificationError(f"contract footprint is a {g['type']}, expected a Polygon")
        ring = g["coordinates"][0][:-1]
        out.append(
            {
                "volume": {
                    "outline_polygon": {"vertices": [{"lng": x, "lat": y} for x, y in ring]},
                    "altitude_lower": {"value": p["altitude_lower_m"], "reference": "W84", "units": "M"},
                    "altitude_upper": {"value": p["altitude_upper_m"], "reference": "W84", "units": "M"},
                },
                "time_start": {"value": p["time_start"], "format": "RFC3339"},
                "time_end": {"value": p["time_end"], "format": "RFC3339"},
            }
        )
    return out


def fetch_snapshot(client: Any, operation_ids: set[str] | None = None, on_progress: Any = None) -> Snapshot:
    """Read everything from a running service through its HTTP API (``client``: an httpx.Client).

    With ``operation_ids`` only those operations are kept (e.g. one benchmark run's).
    The published volumes come from the F3548 endpoint ``GET /uss/v1/operational_intents/{id}`` when it
    answers (it needs the ``utm.strategic_coordination`` scope), else from the contract GeoJSON.
    """

    def get(path: str, **params: Any) -> Any:
        r = client.get(path, params=params)
        r.raise_for_status()
        return r.json()

    airspace = get("/airspace")
    constraints = get("/constraints").get("features", [])
    ops: list[dict[str, Any]] = []
    while True:
        page = get("/operations", limit=1000, offset=len(ops))["operations"]
        ops.extend(page)
        if len(page) < 1000:
            break
    if operation_ids is not None:
        ops = [o for o in ops if o["id"] in operation_ids]
    volumes: dict[str, list[dict[str, Any]]] = {}
    use_uss = True
    accepted = [o for o in ops if o["state"] == "Accepted"]
    for k, op in enumerate(accepted):
        vols = None
        if use_uss:
            r = client.get(f"/uss/v1/operational_intents/{op['id']}")
            if r.status_code == 200:
                vols = r.json()["operational_intent"]["details"]["volumes"]
            else:
                use_uss = False
        if vols is None:
            vols = contract_volumes(get(f"/operations/{op['id']}/contract"))
        volumes[op["id"]] = vols
        if on_progress is not None:
            on_progress(k + 1, len(accepted))
    return Snapshot(airspace=airspace, constraints=constraints, operations=ops, volumes=volumes)


def flights_of(snapshot: Snapshot) -> list[ContractFlight]:
    """The accepted operations with their routes and published volumes."""
    out = []
    for op in snapshot.operations:
        if op["state"] != "Accepted" or op["id"] not in snapshot.volumes:
            continue
        if not op.get("route") or not op.get("departure"):
            raise VerificationError(f"accepted operation {op['id']} has no route or departure")
        out.append(
            ContractFlight(
                operation_id=op["id"],
                waypoints=np.asarray(op["route"]["coordinates"], dtype=float)[:, :2],
                departure=parse_time(op["departure"]),
                cruise_speed_mps=float(op["cruise_speed_mps"]),
                altitude_m=(float(op["altitude_lower_m"]) + float(op["altitude_upper_m"])) / 2.0,
                volumes=snapshot.volumes[op["id"]],
                turn_radius_m=(op.get("flight_model") or {}).get("turn_radius_m"),
            )
        )
    return out
