"""The spec validator of tests/spec_validation.py accepts valid bodies and catches bad ones (incl. $refs
into the sibling YAML files and formats)."""

from __future__ import annotations

import pytest

from tests.spec_validation import f3548_errors, flight_planning_errors
from tests.timeutil import at, iso

T0 = at(hours=1)
TIME = {"value": iso(T0), "format": "RFC3339"}
VOLUME = {
    "volume": {
        "outline_polygon": {
            "vertices": [
                {"lat": 38.0, "lng": -77.0},
                {"lat": 38.0, "lng": -76.99},
                {"lat": 38.01, "lng": -76.99},
            ]
        },
        "altitude_lower": {"value": 50, "reference": "W84", "units": "M"},
        "altitude_upper": {"value": 100, "reference": "W84", "units": "M"},
    },
    "time_start": TIME,
    "time_end": {"value": iso(T0 + 600), "format": "RFC3339"},
}


def test_valid_flight_planning_bodies_pass():
    assert flight_planning_errors("StatusResponse", {"status": "Ready", "api_version": "v0.7.0"}) == []
    plan = {"basic_information": {"usage_state": "Planned", "uas_state": "Nominal", "area": [VOLUME]}}
    body = {"planning_result": "Completed", "flight_plan_status": "Planned", "as_planned": plan}
    assert flight_planning_errors("UpsertFlightPlanResponse", body) == []


@pytest.mark.parametrize(
    "schema,body,needle",
    [
        ("StatusResponse", {"status": "Busy"}, "status"),
        ("UpsertFlightPlanResponse", {"planning_result": "Completed"}, "flight_plan_status"),
        ("UpsertFlightPlanResponse", {"planning_result": "Done", "flight_plan_status": "Planned"}, "Done"),
        # into geotemporal.yaml through a relative $ref: altitude reference must be W84/SFC/Takeoff
        (
            "UpsertFlightPlanResponse",
            {
                "planning_result": "Completed",
                "flight_plan_status": "Planned",
                "as_planned": {
                    "basic_information": {
                        "usage_state": "Planned",
                        "area": [
                            {
                                **VOLUME,
                                "volume": {
                                    **VOLUME["volume"],
                                    "altitude_lower": {"value": 1, "reference": "AGL", "units": "M"},
                                },
                            }
                        ],
                    }
                },
            },
            "AGL",
        ),
        # into telemetry.yaml: uas_state must be one of the FunctionalState values
        (
            "UpsertFlightPlanResponse",
            {
                "planning_result": "Completed",
                "flight_plan_status": "Planned",
                "as_planned": {"basic_information": {"usage_state": "Planned", "uas_state": "Broken"}},
            },
            "Broken",
        ),
        ("ClearAreaResponse", {}, "outcome"),
        ("QueryUserNotificationsResponse", {"user_notifications": [{"message": "x"}]}, "observed_at"),
    ],
)
def test_known_bad_flight_planning_bodies_fail(schema, body, needle):
    errors = flight_planning_errors(schema, body)
    assert errors and any(needle in e for e in errors), errors


def test_f3548_validation():
    good = {
        "exchange": {
            "url": "https://x/uss/v1/y",
            "method": "GET",
            "recorder_role": "Client",
            "request_time": TIME,
            "request_source": "uss1",
        },
        "report_id": "r1",
    }
    assert f3548_errors("ErrorReport", good) == []
    bad = {"exchange": {**good["exchange"], "recorder_role": "Bystander"}}
    assert any("Bystander" in e for e in f3548_errors("ErrorReport", bad))
    assert any("exchange" in e for e in f3548_errors("ErrorReport", {"report_id": "r1"}))
    # a format: Time.value must be a date-time
    bad_time = {"exchange": {**good["exchange"], "request_time": {"value": "yesterday", "format": "RFC3339"}}}
    assert f3548_errors("ErrorReport", bad_time)


def test_unknown_schema_is_an_error_not_a_pass():
    with pytest.raises(KeyError):
        flight_planning_errors("NoSuchSchema", {})


def test_flight_planning_routes_carry_the_interface_operation_ids():
    # the router derives them from the handler names (app.api.wire.camel_case_operation_id)
    import yaml

    from app.api.openapi import openapi_document
    from tests.spec_validation import FLIGHT_PLANNING

    spec = yaml.safe_load(FLIGHT_PLANNING.read_text())["paths"]
    want = {
        (path, verb): op["operationId"]
        for path, item in spec.items()
        for verb, op in item.items()
        if verb in {"get", "put", "post", "delete"}
    }
    ours = openapi_document()["paths"]
    got = {
        (path.removeprefix("/flight_planning/v1"), verb): op["operationId"]
        for path, item in ours.items()
        if path.startswith("/flight_planning/v1/")
        for verb, op in item.items()
    }
    assert got == want
