"""Operations in flight: telemetry ingest, the conformance monitor's decisions, off-nominal volumes.

:mod:`.telemetry` takes position reports and applies the monitor; :mod:`.gap_monitor` (the janitor's)
catches flights that stopped reporting; :mod:`.off_nominal` publishes the volumes of Nonconforming and
Contingent flights; :mod:`.promise` is the contract's promise as the monitor reads it. A client of
:mod:`app.services.operations` (state changes, events); never of the flight_planning interface.
"""
