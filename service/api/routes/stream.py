"""The live stream of a vessel's twin over WebSocket."""

from __future__ import annotations

import asyncio
import json
from typing import Any

from fastapi import APIRouter, WebSocket, WebSocketDisconnect

from service.api.deps import Services, authorize, bearer, client_host, current_origin
from service.api.errors import FieldError
from service.views.twin import twin_stream_message

router = APIRouter()

#: the WebSocket subprotocol of the stream: a client that names it (``Sec-WebSocket-Protocol:
#: asv-twin, bearer.<token>``) is answered with it, and may carry its token in the other one
SUBPROTOCOL = "asv-twin"
#: the prefix of the subprotocol that carries a token (never answered: the server names SUBPROTOCOL)
TOKEN_SUBPROTOCOL_PREFIX = "bearer."


def stream_token(websocket: WebSocket) -> tuple[str | None, str | None]:
    """The client's token (``Authorization: Bearer``, else the ``bearer.<token>`` subprotocol, else
    ``?token=``) and the subprotocol to answer with (:data:`SUBPROTOCOL` when offered, else none)."""
    offered = [str(p) for p in websocket.scope.get("subprotocols") or ()]
    in_protocol = next(
        (p[len(TOKEN_SUBPROTOCOL_PREFIX) :] for p in offered if p.startswith(TOKEN_SUBPROTOCOL_PREFIX)), None
    )
    token = bearer(websocket.headers.get("authorization")) or in_protocol or websocket.query_params.get("token")
    return token, (SUBPROTOCOL if SUBPROTOCOL in offered else None)


@router.websocket("/v1/vessels/{vessel_id}/stream")
async def stream(websocket: WebSocket, vessel_id: str) -> None:
    """A JSON message on every new revision (``type: twin``) and prediction (``type: prediction``).
    Token: ``Authorization: Bearer``, or (browsers, which cannot set headers on a WebSocket) the
    subprotocols ``asv-twin`` and ``bearer.<token>`` (answered ``asv-twin``), or ``?token=`` (kept
    for old clients; the logs redact it, but a URL travels through proxies and histories); refused
    with close code 4401, 4403, 4404, 4422 or 4429 (4000 + the HTTP status it would have had), the
    reason ``<field>: <reason>``. The client may send ``{"since": revision}`` to get the stored
    revisions after that one first (anything else is answered ``{"type": "error", ...}``)."""
    svc: Services = websocket.app.state.services
    token, subprotocol = stream_token(websocket)
    # accepted, then closed with an application code (4000 + the HTTP status: 4401, 4403, 4404,
    # 4422, 4429): a browser's WebSocket sees close codes, never the status of a refused handshake
    refusal = None
    try:
        authorize(svc, token, client_host(websocket), vessel_id)
    except FieldError as exc:
        refusal = (4000 + exc.status_code, f"{exc.field}: {exc.detail}"[:120])
    await websocket.accept(subprotocol=subprotocol)
    if refusal is not None:
        await websocket.close(code=refusal[0], reason=refusal[1])
        return
    queue = svc.hub.subscribe(vessel_id)

    async def receive() -> None:
        while True:
            text = await websocket.receive_text()
            try:
                since = json.loads(text).get("since")
                if since is not None and (not isinstance(since, int) or since < 0):
                    raise ValueError
            except (ValueError, AttributeError, TypeError):
                await websocket.send_json({"type": "error", "message": 'send {"since": <revision number>}'})
                continue
            rows = await asyncio.to_thread(svc.store.revisions.history, vessel_id, since, 1000)
            origin = current_origin(svc, vessel_id)
            for r in rows:
                await websocket.send_json(twin_stream_message(r, origin))

    async def send() -> None:
        while True:
            msg: dict[str, Any] = await queue.get()
            await websocket.send_json(msg)

    tasks = [asyncio.create_task(receive()), asyncio.create_task(send())]
    try:
        await asyncio.wait(tasks, return_when=asyncio.FIRST_COMPLETED)
    except WebSocketDisconnect:
        pass
    finally:
        for t in tasks:
            t.cancel()
        svc.hub.unsubscribe(vessel_id, queue)
