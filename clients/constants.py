"""Numbers the clients share: units, the service's limits per request, where the service is, and
the defaults of the gateways (the NMEA/AIS adapters, the HTTP client and the command line).

One definition each; every module of :mod:`clients` imports them from here.
"""

from __future__ import annotations

import re

# --- units and ranges ----------------------------------------------------------------------------
#: one knot in m/s (one nautical mile, 1852 m, per hour)
KNOT_MPS = 1852.0 / 3600.0
#: a vessel slower than this [kn] that gives no course over ground is at rest (NMEA and AIS alike)
STATIONARY_SOG_KN = 0.2
#: the largest |latitude| and |longitude| [deg]
LAT_LIMIT_DEG = 90.0
LON_LIMIT_DEG = 180.0
#: the service's ranges of the optional sensor fields (service.api.schemas.common.LIMITS): surge and |sway|
#: through the water [m/s], apparent wind speed [m/s]
U_W_RANGE_MPS = (-10.0, 30.0)
V_W_LIMIT_MPS = 15.0
WIND_SPEED_LIMIT_MPS = 80.0

# --- the simulated vessel ------------------------------------------------------------------------
#: the optional sensors a simulated vessel may carry: a speed log (u_w), a two-axis log (u_w, v_w),
#: an anemometer (the apparent wind); :mod:`clients.simulated_vessel`
SIMULATED_SENSORS = ("log", "log2", "anemometer")
#: what it carries unless told otherwise
DEFAULT_SIMULATED_SENSORS = ("log2", "anemometer")

# --- NMEA 0183 framing (vessel sentences and AIS alike) --------------------------------------------
#: a sentence ends with ``*hh``: two hex digits, the XOR of the characters between ``$``/``!`` and ``*``
NMEA_CHECKSUM_RE = re.compile(r"\*[0-9A-Fa-f]{2}$")

# --- the service's limits per request ------------------------------------------------------------
#: targets in one ``POST /v1/vessels/{id}/targets`` (more is a 422)
MAX_TARGETS_PER_POST = 1000
#: samples in one page of ``GET /v1/vessels/{id}/telemetry`` (its ``limit`` at most)
MAX_TELEMETRY_PAGE = 10_000

# --- where the service is --------------------------------------------------------------------------
#: the host every local service, test and demo binds to and talks to (loopback only)
LOOPBACK_HOST = "127.0.0.1"
DEFAULT_PORT = 8000
#: the service's URL unless ``ASV_TWIN_URL`` names another
DEFAULT_URL = f"http://{LOOPBACK_HOST}:{DEFAULT_PORT}"
URL_ENV = "ASV_TWIN_URL"
#: the admin token (registers vessels), in the environment of the command line and the service
ADMIN_TOKEN_ENV = "ASV_TWIN_ADMIN_TOKEN"
#: a vessel's gateway token, in the environment of ``asv-twin gateway-nmea``
TOKEN_ENV = "ASV_TWIN_TOKEN"

# --- the HTTP client -------------------------------------------------------------------------------
#: seconds an HTTP request may take (connect, read, write, pool) before it fails (and is retried)
REQUEST_TIMEOUT_S = 30.0
#: samples per ``POST .../telemetry`` the client sends at most (it splits longer lists)
TELEMETRY_BATCH_SAMPLES = 1000

# --- the NMEA gateway ------------------------------------------------------------------------------
#: vessel time [s] a heading, rate of turn, course, rpm, rudder angle, water speed or wind stays
#: usable after it came
NMEA_MAX_AGE_S = 5.0
#: vessel time [s] after which an AIS target not heard again is dropped from the table
TARGET_TTL_S = 180.0
#: the gateway posts every this many samples ...
NMEA_BATCH_SIZE = 50
#: ... or every this many seconds of wall time
NMEA_BATCH_INTERVAL_S = 1.0
#: wall time [s] a line source waits for input before it yields None (the gateway's clock tick)
SOURCE_TICK_S = 0.2
