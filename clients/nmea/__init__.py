"""NMEA 0183 gateway: vessel sentences (and AIS) from a file, stdin, TCP or UDP to the service.

``asv-twin gateway-nmea`` (clients/cli.py) runs it; its parts, one module each:

:mod:`clients.nmea.sentences`
    :class:`NmeaParser` turns NMEA 0183 lines into readings (pynmea2) and asks
    :class:`clients.telemetry_mapping.SampleMapper` (the one mapping of every gateway, with
    :class:`ActuatorMap` for the inputs) for the samples: every reason a line is refused.
:mod:`clients.nmea.sensors`
    The speed log (VHW, VBW) and the wind (MWV, VWT, MWD) -> the readings of the samples' optional
    sensor fields (``u_w``, ``v_w``, the apparent wind).
:mod:`clients.nmea.fields`
    The field helpers both build on (text and numbers of a parsed sentence).
:mod:`clients.nmea.sources`
    :class:`FileSource`, :class:`TcpSource` and :class:`UdpSource` read lines (``open_source``
    picks one from ``--source``).
:mod:`clients.nmea.gateway`
    :class:`NmeaGateway` posts the samples and the AIS targets (:class:`clients.ais.AisTracker`)
    through :class:`clients.service_client.ServiceClient`; :func:`summary` reports the run.
"""

from clients.nmea.gateway import GatewayReport, NmeaGateway, summary
from clients.nmea.sentences import (
    ABSENT_INPUTS,
    APPROXIMATIONS,
    DROP_REASONS,
    SKIP_REASONS,
    ActuatorMap,
    NmeaParser,
    Sample,
    wrap_pi,
)
from clients.nmea.sources import (
    MAX_LINE_CHARS,
    FileSource,
    Line,
    LineSplitter,
    Source,
    TcpSource,
    UdpSource,
    open_source,
)

__all__ = [
    "ABSENT_INPUTS",
    "APPROXIMATIONS",
    "DROP_REASONS",
    "MAX_LINE_CHARS",
    "SKIP_REASONS",
    "ActuatorMap",
    "FileSource",
    "GatewayReport",
    "Line",
    "LineSplitter",
    "NmeaGateway",
    "NmeaParser",
    "Sample",
    "Source",
    "TcpSource",
    "UdpSource",
    "open_source",
    "summary",
    "wrap_pi",
]
