"""The asv-twin service: telemetry in, live twins out, over HTTP and WebSocket.

Four parts, each a subpackage, lowest first; each imports only the parts below it
(``tests/test_architecture.py`` checks it):

* :mod:`service.store`: persistence: the tables and their migrations, one repository per resource
  behind typed records, the writer thread, the directory, leases and change notices;
* :mod:`service.views`: what the service shows: the twin as the API serves it, positions out, the
  WebSocket fan-out, the Prometheus metrics and the Rerun recording with its layout;
* :mod:`service.compute`: the twin's work off the event loop: the scheduler, the worker, the jobs
  that cross into the compute processes, the processes' passes, the executors (local or Ray),
  readiness, AIS obstacles and fault injection;
* :mod:`service.api`: the HTTP surface (routes, schemas, dependencies, refusals, middleware,
  tokens, rate limits) and the replica it serves (its container, the other replicas' changes).

:mod:`service.app` composes them (``service.app:app``), :mod:`service.settings` is the one reader
of the environment, :mod:`service.cli` is ``asv-twin serve``.
"""
