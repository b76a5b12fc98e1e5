"""The routes of API v1, one router per resource: :mod:`~service.routes.ops` (healthz, metrics),
:mod:`~service.routes.vessels`, :mod:`~service.routes.tokens`, :mod:`~service.routes.telemetry`,
:mod:`~service.routes.twin`, :mod:`~service.routes.simulate` (what-if),
:mod:`~service.routes.targets` and :mod:`~service.routes.stream`.
Thin: the work is in the repository, the worker, :mod:`service.positions` and twin_core."""
