"""The InterUSS flight_planning v1 interface: the qualifier's test driver plans our operations.

:mod:`.plans` holds the use cases (upsert, delete, clear area, readiness, notifications);
:mod:`.checks` what a request is checked against; :mod:`.writes` the operation each plan creates or
changes; :mod:`.notices` the user notifications. A client of :mod:`app.services.operations` and
:mod:`app.services.uss`, never the reverse.
"""
