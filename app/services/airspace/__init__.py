"""The shared airspace: its import, temporary constraints, and changes propagated to operations.

:mod:`.importing` replaces the airspace; :mod:`.constraints` adds and ends temporary NFZs;
:mod:`.changes` re-plans or rejects the operations a change meets. (A process's cached view of the
airspace, :mod:`app.services.airspace_view`, is part of the shared kernel: every use case's context
holds it.)
"""
