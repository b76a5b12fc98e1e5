"""The routes of API v1, one router per resource: :mod:`~service.api.routes.ops` (healthz, metrics),
:mod:`~service.api.routes.vessels`, :mod:`~service.api.routes.tokens`, :mod:`~service.api.routes.telemetry`,
:mod:`~service.api.routes.twin`, :mod:`~service.api.routes.simulate` (what-if),
:mod:`~service.api.routes.targets` and :mod:`~service.api.routes.stream`.
Thin: the work is in the repository, the worker, :mod:`service.views.positions` and twin_core."""
