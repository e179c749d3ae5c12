"""The records the use cases exchange with the repositories and the API: pure values, no ORM, no HTTP.

``operations`` (intents, operations, volumes, jobs), ``airspace`` (extents, constraints, the airspace in
force), ``flight`` (position reports, operator events, conformance), ``flight_planning`` (flight plans,
user notifications, USS reports). The adapters may import these modules and :mod:`app.services.ports`,
nothing else of the services.
"""
