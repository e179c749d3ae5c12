"""Observability shared by every layer: the log context (request, operation, job ids) and the log format.

No third-party imports: the use cases may bind an operation id here. The Prometheus metrics themselves
live in :mod:`app.adapters.metrics` (behind the :class:`app.services.process_ports.Metrics` port)
and, for HTTP,
in :mod:`app.api.observe`.
"""
