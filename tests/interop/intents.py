"""InterUSS's standard conflicting flights (``conflicting_flights.yaml`` of their uss_qualifier test data),
as their own ``FlightInfoTemplate`` type, moved onto our DC scenario.

Their wheel ships no test data, so the shapes are written out here as their YAML has them: polygons in
degrees around (0, 0) (about a metre per 0.00001 degree), W84 altitudes in metres, times offset from
the time of evaluation (-1 s to +45 min, resolved at each request as uss_qualifier does). Their
``relative_translation`` transformation moves them onto the reference point (default: vertiport 4,
"School", of ``../shared/scenarios/washington-dc.geojson``, well clear of the no-fly zones).

Runs in the interop venv (Python 3.13, ``interuss-monitoring``), never in the service's Python.
"""

from __future__ import annotations

from typing import Any

from implicitdict import ImplicitDict
from monitoring.monitorlib.clients.flight_planning.flight_info import FlightInfo
from monitoring.monitorlib.clients.flight_planning.flight_info_template import FlightInfoTemplate
from monitoring.monitorlib.temporal import TestTimeContext

#: Vertiport 4 ("School") of the DC scenario, WGS84 degrees: the nearest no-fly zone is over 1 km away.
DC_REFERENCE = (-76.97777748033903, 38.93608171688985)

FLIGHT1 = [(-0.00015, -0.00020), (-0.00015, 0.00010), (0.00050, 0.00010), (0.00055, -0.00025)]
FLIGHT2 = [(-0.00020, 0.00020), (0.00000, -0.00025), (0.00020, 0.00015), (0.00000, 0.00050)]


def _time(offset: str) -> dict[str, Any]:
    return {"offset_from": {"starting_from": {"time_during_test": "TimeOfEvaluation"}, "offset": offset}}


def _intent(
    vertices: list[tuple[float, float]], lower_m: float, upper_m: float, usage: str, uas: str, priority: int
) -> dict[str, Any]:
    return {
        "basic_information": {
            "usage_state": usage,
            "uas_state": uas,
            "area": [
                {
                    "outline_polygon": {"vertices": [{"lng": x, "lat": y} for x, y in vertices]},
                    "altitude_lower": {"value": lower_m, "reference": "W84", "units": "M"},
                    "altitude_upper": {"value": upper_m, "reference": "W84", "units": "M"},
                    "start_time": _time("-1s"),
                    "end_time": _time("45m"),
                }
            ],
        },
        "astm_f3548_21": {"priority": priority},
    }


#: name -> the template, as conflicting_flights.yaml resolves them (its deltas applied). Flight 2 at
#: priority 0 is their ``equal_prio_flight2_planned``; ``flight2_nonconforming`` is the shape of their
#: ``equal_prio_flight2_nonconforming`` at flight 2's priority 100.
INTENTS: dict[str, dict[str, Any]] = {
    "flight1_planned": _intent(FLIGHT1, 0.01, 30, "Planned", "Nominal", 0),
    "flight1_activated": _intent(FLIGHT1, 0.02, 30, "InUse", "Nominal", 0),
    "equal_prio_flight2_planned": _intent(FLIGHT2, 0.10, 28, "Planned", "Nominal", 0),
    "flight2_planned": _intent(FLIGHT2, -1.07, 28, "Planned", "Nominal", 100),
    "flight2_activated": _intent(FLIGHT2, 0.08, 28, "InUse", "Nominal", 100),
    "flight2_nonconforming": _intent(FLIGHT2, 0.12, 28, "InUse", "OffNominal", 100),
}


def template(name: str, reference: tuple[float, float] = DC_REFERENCE) -> FlightInfoTemplate:
    """Their ``FlightInfoTemplate`` for ``name``, translated onto ``reference`` (lng, lat degrees)."""
    body = dict(INTENTS[name])
    lng, lat = reference
    body["transformations"] = [{"relative_translation": {"degrees_east": lng, "degrees_north": lat}}]
    return ImplicitDict.parse(body, FlightInfoTemplate)


def resolve(name: str, reference: tuple[float, float] = DC_REFERENCE) -> FlightInfo:
    """The ``FlightInfo`` for ``name`` with its times resolved now (as uss_qualifier does per request)."""
    return template(name, reference).resolve(TestTimeContext().evaluate_now())
