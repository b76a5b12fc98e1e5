"""The asv-twin service: telemetry in, live twins out, over HTTP and WebSocket.

Four parts, each a subpackage, importing one way (``tests/test_architecture.py`` checks it):

* :mod:`service.api`: the HTTP surface: routes, request and response schemas, dependencies,
  refusals, middleware, tokens and rate limits;
* :mod:`service.views`: what the service shows: the twin as the API serves it, the WebSocket
  fan-out, the Prometheus metrics and the Rerun recording with its layout;
* :mod:`service.compute`: the twin's work off the event loop: the scheduler, the worker, the jobs
  that cross into the compute processes, the processes' passes, the executors (local or Ray);
* :mod:`service.store`: persistence: the tables and their migrations, one repository per resource
  behind typed records, the writer thread, leases, change notices and replication.

:mod:`service.app` composes them (``service.app:app``), :mod:`service.settings` is the one reader
of the environment, :mod:`service.cli` is ``asv-twin serve``.
"""
