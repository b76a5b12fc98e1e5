"""What the clients read from the environment, in one place (the service's own is
:class:`service.settings.Settings`): where the service is and the tokens of the command line,
the Signal K server's credentials, and where the test servers and browsers are installed."""

from __future__ import annotations

import os
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

from clients.constants import ADMIN_TOKEN_ENV, DEFAULT_URL, TOKEN_ENV, URL_ENV

#: the Signal K token's and password's environment variables (never on the command line: a
#: process list shows it)
SIGNALK_TOKEN_ENV = "SIGNALK_TOKEN"
SIGNALK_PASSWORD_ENV = "SIGNALK_PASSWORD"
#: where signalk-server is installed for the tests (default: under ~/.cache/asv-twin)
SIGNALK_DIR_ENV = "ASV_TWIN_SIGNALK_DIR"
#: the Chromium the dashboard checks run (default: the first on the PATH)
CHROMIUM_ENV = "ASV_TWIN_CHROMIUM"
#: Ray's own variables for a cluster's token (the token, or a file that holds it)
RAY_TOKEN_ENV = "RAY_AUTH_TOKEN"
RAY_TOKEN_PATH_ENV = "RAY_AUTH_TOKEN_PATH"


@dataclass(frozen=True)
class ClientSettings:
    """The clients' settings (module docstring); None where the environment has no value."""

    url: str = DEFAULT_URL
    admin_token: str | None = None
    token: str | None = None
    signalk_token: str | None = None
    signalk_password: str | None = None
    signalk_dir: Path | None = None
    chromium: str | None = None
    ray_token: str | None = None
    ray_token_path: str | None = None

    @classmethod
    def from_environment(cls, env: Mapping[str, str] | None = None) -> ClientSettings:
        """The settings of ``env`` (default: this process's environment); an empty value counts
        as none (the password excepted: an empty password is one)."""
        env = os.environ if env is None else env

        def value(name: str) -> str | None:
            return env.get(name) or None

        signalk_dir = value(SIGNALK_DIR_ENV)
        return cls(
            url=value(URL_ENV) or DEFAULT_URL,
            admin_token=value(ADMIN_TOKEN_ENV),
            token=value(TOKEN_ENV),
            signalk_token=value(SIGNALK_TOKEN_ENV),
            signalk_password=env.get(SIGNALK_PASSWORD_ENV),
            signalk_dir=Path(signalk_dir) if signalk_dir else None,
            chromium=value(CHROMIUM_ENV),
            ray_token=(env.get(RAY_TOKEN_ENV) or "").strip() or None,
            ray_token_path=value(RAY_TOKEN_PATH_ENV),
        )
