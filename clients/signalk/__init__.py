"""Signal K gateway: a Signal K server's deltas to the service, and the twin's estimate back.

``asv-twin gateway-signalk`` (clients/cli.py) runs it; its parts, one module each:

:mod:`clients.signalk.mapping`
    :class:`SignalKMapping` turns deltas into readings of :mod:`clients.telemetry_mapping` (the
    one mapping of a sample, shared with ``gateway-nmea``) and the other vessels into targets:
    every path read and every reason a value is refused.
:mod:`clients.signalk.connection`
    :class:`SignalKStream`: the server's WebSocket stream, authenticated (:class:`SignalKAuth`: a
    token, or a user logged in and renewed), reconnected with backoff.
:mod:`clients.signalk.gateway`
    :class:`SignalKGateway` posts the samples and targets through
    :class:`clients.forwarder.Forwarder`; :func:`summary` reports the run.
:mod:`clients.signalk.publish`
    :class:`TwinPublisher` (``--publish``): the twin's current, true wind and predicted track back
    to the server as deltas of its own source.
"""

from clients.signalk.connection import SignalKAuth, SignalKAuthError, SignalKStream, ssl_context_for
from clients.signalk.gateway import SignalKGateway, subscriptions, summary
from clients.signalk.mapping import SignalKMapping, SignalKTargets

__all__ = [
    "SignalKAuth",
    "SignalKAuthError",
    "SignalKGateway",
    "SignalKMapping",
    "SignalKStream",
    "SignalKTargets",
    "ssl_context_for",
    "subscriptions",
    "summary",
]
