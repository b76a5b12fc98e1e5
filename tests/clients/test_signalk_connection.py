"""clients.signalk.connection without a server: the URLs of a server, TLS contexts, and when a
logged-in token is renewed (its JWT expiry); clients.signalk.publish's values of a twin revision."""

from __future__ import annotations

import base64
import json
import math
import ssl
import time

import pytest

from clients.signalk.connection import SignalKAuth, SignalKAuthError, _expiry, ssl_context_for, urls_of
from clients.signalk.publish import route_of, twin_values


def jwt(claims: dict) -> str:
    def b64(data: dict) -> str:
        return base64.urlsafe_b64encode(json.dumps(data).encode()).rstrip(b"=").decode()

    return f"{b64({'alg': 'HS256'})}.{b64(claims)}.signature"


def test_the_stream_and_http_urls_of_a_server():
    assert urls_of("ws://10.0.0.5:3000") == (
        "ws://10.0.0.5:3000/signalk/v1/stream?subscribe=none",
        "http://10.0.0.5:3000",
    )
    assert urls_of("wss://boat.local:3443/") == (
        "wss://boat.local:3443/signalk/v1/stream?subscribe=none",
        "https://boat.local:3443",
    )
    for bad in ("http://10.0.0.5:3000", "10.0.0.5:3000", "ws://"):
        with pytest.raises(ValueError, match="ws://HOST:PORT"):
            urls_of(bad)


def test_tls_is_verified_unless_told_otherwise():
    assert ssl_context_for("ws://127.0.0.1:3000") is None
    verified = ssl_context_for("wss://boat.local:3443")
    assert verified is not None and verified.verify_mode == ssl.CERT_REQUIRED and verified.check_hostname
    insecure = ssl_context_for("wss://boat.local:3443", insecure=True)
    assert insecure is not None and insecure.verify_mode == ssl.CERT_NONE
    with pytest.raises(ValueError, match="wss://"):
        ssl_context_for("ws://127.0.0.1:3000", insecure=True)
    with pytest.raises(FileNotFoundError):
        ssl_context_for("wss://boat.local:3443", ca_file="/nonexistent/ca.pem")


def test_a_logged_in_token_is_renewed_a_minute_before_it_expires(monkeypatch):
    logins: list[int] = []
    auth = SignalKAuth(user="twin", password="pw")

    def login(self, http_base, ssl_context):
        logins.append(1)
        self.token, self._expires = jwt({"id": "twin", "exp": time.time() + 30 + 600 * (len(logins) > 1)}), None
        self._expires = _expiry(self.token)

    monkeypatch.setattr(SignalKAuth, "login", login)
    first = auth.current("http://x", None)
    assert len(logins) == 1 and first is not None
    second = auth.current("http://x", None)  # expires in 30 s: renewed
    assert len(logins) == 2 and second != first
    assert auth.current("http://x", None) == second and len(logins) == 2  # 10 min left: kept
    auth.refused()  # refused by the server: logged in again on the next use
    auth.current("http://x", None)
    assert len(logins) == 3
    given = SignalKAuth(token=jwt({"id": "dev"}))
    assert given.current("http://x", None) == given.token and _expiry(given.token) is None
    with pytest.raises(SignalKAuthError):
        given.refused()  # a given token cannot be renewed
    with pytest.raises(ValueError):
        SignalKAuth(token="t", user="u", password="p")
    with pytest.raises(ValueError):
        SignalKAuth(user="u")


def test_what_is_written_back_of_a_revision():
    twin = {
        "t_s": 100.0,
        "environment": {
            "current": {"north_mps": 0.3, "east_mps": -0.4, "std_mps": 0.01},
            "wind": {"speed_mps": 7.0, "from_rad": -0.5},
        },
        "knowledge": {"current": {"known": True, "how": "measured"}},
    }
    values = {v["path"]: v["value"] for v in twin_values(twin)}
    # the current flows toward set (from north, clockwise): north 0.3, east -0.4 -> 0.5 m/s toward 360 - 53.13 deg
    assert values["environment.current"]["drift"] == pytest.approx(0.5)
    assert math.degrees(values["environment.current"]["setTrue"]) == pytest.approx(306.869898)
    assert values["environment.wind.directionTrue"] == pytest.approx(2 * math.pi - 0.5)
    assert values["environment.wind.speedOverGround"] == 7.0
    unknown = {
        **twin,
        "knowledge": {"current": {"known": False}},
        "environment": {"current": twin["environment"]["current"]},
    }
    assert twin_values(unknown) == []  # a current it does not know is not written, nor a wind it has none of
    route = route_of({"revision": 7, "t": [0.0, 1.0], "geodetic": [[59.9, 10.7], [59.91, 10.71]]}, "boat-1")
    assert route is not None and route["feature"]["geometry"]["coordinates"] == [[10.7, 59.9], [10.71, 59.91]]
    assert route_of({"revision": 7, "t": [0.0], "geodetic": None}, "boat-1") is None  # no origin: no lat/lon
